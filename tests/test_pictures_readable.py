"""Pictures a person can read: drawn grasps differ in colour, grippers stand out from the objects, the
canvas has no blank part, legends beside (not over) the grippers, histograms, calibration and loss curves
that say what they show. Content is checked on the rendered pixels and artists, not on the file size."""

from __future__ import annotations

import numpy as np
import pytest

from gtg_data.candidates.plot import (
    SCORE_CMAP,
    draw_grasps,
    grasp_colours,
    muted,
    plot_grasps,
    spread_sample,
)
from gtg_data.grasp import GraspArray

K = np.array([[600.0, 0, 640], [0, 600.0, 360], [0, 0, 1]])


def _grasps(n=30, lo=-0.341, hi=-0.339, seed=0, spread=0.1):
    rng = np.random.default_rng(seed)
    a = np.zeros((n, 17), np.float32)
    a[:, 0] = np.linspace(lo, hi, n)
    a[:, 1], a[:, 2], a[:, 3] = 0.05, 0.02, 0.02
    a[:, 4:13] = np.eye(3).ravel()
    a[:, 13:16] = np.c_[rng.uniform(-spread, spread, (n, 2)), np.full(n, 0.5)]
    return GraspArray(a)


def _png(path):
    import matplotlib.image as mpimg

    return mpimg.imread(path)[..., :3]


def _blank_share(img):
    """Largest share of the canvas width or height made of uniform white columns/rows."""
    white = (img > 0.97).all(axis=2)
    cols, rows = white.all(axis=0), white.all(axis=1)
    return max(cols.mean(), rows.mean())


def test_close_scores_get_separate_colours():
    g = _grasps()
    cols, _, sm = grasp_colours("score", g.scores, len(g))
    assert len(np.unique(np.round(cols, 3), axis=0)) == len(g)  # 30 scores within 0.002: 30 colours
    assert sm.norm.vmin == pytest.approx(-0.341, abs=1e-6) and sm.norm.vmax == pytest.approx(-0.339, abs=1e-6)
    fixed, _, _ = grasp_colours("score", g.scores, len(g), score_scale="fixed")
    assert np.abs(fixed - fixed[0]).max() < 0.02  # what the fixed -1..1 scale did: one colour for all


def test_prediction_png_colours_crop_and_title(tmp_path):
    import matplotlib.pyplot as plt

    g = _grasps(spread=0.08)
    rgb = np.full((720, 1280, 3), 200, np.uint8)
    rgb[300:420, 500:700] = (230, 120, 20)  # an orange object under the grippers
    # the workspace: a cloud covering the left 60 % of the image
    uu, vv = np.meshgrid(np.linspace(40, 760, 60), np.linspace(40, 680, 60))
    ws = np.c_[(uu.ravel() - 640) / 600 * 0.5, (vv.ravel() - 360) / 600 * 0.5, np.full(uu.size, 0.5)]
    fig = draw_grasps(g, rgb=rgb, K=K, points=ws, color_by="score", values=g.scores, title="top grasps")
    ax = fig.axes[0]
    x0, x1 = ax.get_xlim()
    assert x1 < 900 and x0 < 60  # cropped to the workspace (and grasps), not the whole 1280 px
    title = fig._suptitle.get_text()
    assert "30 of 30 drawn, scores -0.341..-0.339" in title
    plt.close(fig)
    path = plot_grasps(tmp_path / "p.png", g, rgb=rgb, K=K, points=ws, color_by="score", values=g.scores)
    img = _png(path)
    assert _blank_share(img) < 0.1  # no blank third
    cmap = plt.get_cmap(SCORE_CMAP)
    for end in (0.0, 1.0):  # the lowest and the highest drawn grasp: both ends of the colour map on the image
        c = np.asarray(cmap(end)[:3])
        assert (np.abs(img - c).max(axis=2) < 0.08).sum() > 20
    # grippers have a black outline: dark pixels next to the coloured lines, on a light muted image
    assert (img.max(axis=2) < 0.15).sum() > 200
    m = muted(rgb)
    sat = m.max(axis=2) - m.min(axis=2)
    assert sat.max() < 0.3 * (230 - 20) / 255 + 0.01  # the orange object is muted: no gripper-like colour


def test_class_legend_beside_the_picture_and_title_close():
    import matplotlib.pyplot as plt

    g = _grasps(40, -1, 1, spread=0.15)
    cls = np.array([0, 1, 2, 2] * 10)
    rgb = np.full((720, 1280, 3), 120, np.uint8)
    fig = draw_grasps(g, rgb=rgb, K=K, color_by="class", values=cls, title="candidates")
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    ax = fig.axes[0].get_window_extent(r)
    (leg,) = fig.legends
    lb = leg.get_window_extent(r)
    assert lb.y1 <= ax.y0 + 1  # below the image: never over a gripper
    tb = fig._suptitle.get_window_extent(r)
    assert tb.y0 - ax.y1 < 0.06 * fig.bbox.height  # no large gap under the title
    texts = [t.get_text() for t in leg.get_texts()]
    assert texts[0].startswith("collision: 25% of all (10)")
    cols = [h.get_color() for h in leg.legend_handles]
    assert len(set(cols)) == 3
    plt.close(fig)


def test_spread_sample_fewer_overlaps_every_class():
    g = _grasps(600, -1, 1, spread=0.2, seed=3)
    cls = np.r_[np.zeros(540, int), np.ones(50, int), np.full(10, 2)]
    sel = spread_sample(g, 40, seed=0, classes=cls)
    assert len(sel) == 40 and len(np.unique(sel)) == 40
    assert set(cls[sel]) == {0, 1, 2}

    def min_gap(idx):
        t = g.translations[idx]
        d = np.linalg.norm(t[:, None] - t[None], axis=2)
        return d[np.triu_indices(len(idx), 1)].min()

    rnd = np.random.default_rng(0).choice(600, 40, replace=False)
    assert min_gap(spread_sample(g, 40, seed=0)) > 2 * min_gap(rnd)


def test_histogram_two_cameras_side_by_side(tmp_path):
    from gtg_data.plots.histogram import CAMERA_COLOURS, histogram_bars, plot_score_histogram

    edges = np.linspace(-1, 1, 21)
    k = np.r_[[500], np.zeros(4), [200], np.zeros(4), np.full(10, 30)]
    r = np.r_[[300], np.zeros(4), [250], np.zeros(4), np.full(10, 40)]
    stats = {"score_histogram": {"bin_edges": edges.tolist(), "kinect": k.tolist(), "realsense": r.tolist()},
             "class_counts": {"kinect": {"collision": 500, "low_quality": 200, "feasible": 300},
                              "realsense": {"collision": 300, "low_quality": 250, "feasible": 400}}}
    bars = histogram_bars(stats)
    assert [b[0] for b in bars] == ["kinect", "realsense"]
    (_, lk, wk, _), (_, lr, _, _) = bars
    assert np.all(lk + wk <= lr + 1e-12) and np.all(lr < edges[1:])  # side by side inside each bin, no overlap
    plot_score_histogram(stats, tmp_path / "h.png")
    img = _png(tmp_path / "h.png")
    from matplotlib.colors import to_rgb

    near = {cam: (np.abs(img - np.asarray(to_rgb(c))).max(axis=2) < 0.05).sum() for cam, c in CAMERA_COLOURS.items()}
    assert min(near.values()) > 500  # both cameras' own colours are on the canvas, unblended
    blend = (np.asarray(to_rgb(CAMERA_COLOURS["kinect"])) + np.asarray(to_rgb(CAMERA_COLOURS["realsense"]))) / 2
    assert (np.abs(img - blend).max(axis=2) < 0.05).sum() < 50  # no overlaid-bars mixture


def test_calibration_few_trials_n_per_point_no_empty_bins(tmp_path, monkeypatch):
    import matplotlib.axes

    from gtg_data.sim.figures import calibration_points, plot_calibration
    from gtg_data.sim.stats import summarize

    t = {"label_cls": np.r_[0, 0, 0, 1, 1, 2, 2, 2], "label_score": np.r_[-1, -1, -1, -0.5, -0.5, 0.12, 0.15, 0.93],
         "friction": np.full(8, 0.4), "success": np.r_[0, 0, 0, 0, 0, 0, 1, 1].astype(bool),
         "force_closure": np.zeros(8, bool), "outcome": np.array(["x"] * 8)}
    edges = np.linspace(0, 1, 11)
    summary = {"by_friction": summarize(t, [0.4], edges)}
    pts = calibration_points(summary, edges)
    assert [(p["x"], p["n"]) for p in pts] == [(-1.0, 3), (-0.5, 2), (pytest.approx(0.15), 2), (pytest.approx(0.95), 1)]
    texts, ticks = [], []
    real_annotate, real_ticks = matplotlib.axes.Axes.annotate, matplotlib.axes.Axes.set_xticks
    monkeypatch.setattr(matplotlib.axes.Axes, "annotate",
                        lambda self, text, *a, **k: texts.append(text) or real_annotate(self, text, *a, **k))
    monkeypatch.setattr(matplotlib.axes.Axes, "set_xticks",
                        lambda self, t, *a, **k: ticks.append(list(t)) or real_ticks(self, t, *a, **k))
    plot_calibration(summary, tmp_path / "c.png", edges=edges)
    assert sorted(texts) == sorted(["n=3", "n=2", "n=2", "n=1"])
    assert ticks[-1] == pytest.approx([-1.0, -0.5, 0.15, 0.95])  # the 8 empty bins get no tick


def test_loss_curves_whole_epochs_and_member_title(tmp_path, monkeypatch):
    import matplotlib.figure

    from gtg_data.train.metrics import loss_curves_title, plot_loss_curves

    rows = [{"epoch": e, "train_mse": 1 / (e + 1), "val_mse": 0.5 / (e + 1)} for e in range(2)]
    assert loss_curves_title({"member 1": rows}) == "GtG 2.0 training: member 1"
    assert loss_curves_title({"member 0": rows, "member 1": rows}) == "GtG 2.0 ensemble training (2 members)"
    seen = {}
    real = matplotlib.figure.Figure.savefig

    def spy(self, *a, **k):
        ax = self.axes[0]
        self.canvas.draw()
        seen["ticks"] = [t for t in ax.get_xticks() if ax.get_xlim()[0] <= t <= ax.get_xlim()[1]]
        seen["title"] = ax.get_title()
        return real(self, *a, **k)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", spy)
    plot_loss_curves(tmp_path / "l.png", {"member 1": rows})
    assert seen["ticks"] == [0.0, 1.0] and seen["title"] == "GtG 2.0 training: member 1"
