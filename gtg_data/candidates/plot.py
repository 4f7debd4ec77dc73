"""PNG pictures of grasps (matplotlib, Agg backend): grippers drawn on the RGB image, or on the cloud.

Each grasp is GraspNet's gripper outline: fingers from x = -0.02 to x = depth at y = +-width/2, and a
2 cm stick behind the palm, in its rotation's x-y plane. With an RGB image and its intrinsics the outlines
are projected onto the image (cropped to where the grasps are, so that the objects can be recognised);
otherwise two orthographic views of the camera-frame cloud (top: x-y, side: x-z) are drawn. Colours:
  color_by="class"   label class (collision / low quality / feasible), legend with each class's share of all
  color_by="score"   score on a FIXED -1..1 colour bar (the scores' own range printed), never stretched
  color_by="source"  raw or inpainted cloud (dual-cloud provenance), legend
  color_by=None      one colour
The title ends with "N of M drawn".
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gtg_data.grasp import GraspArray

DEPTH_BASE = 0.02  # GraspNet evaluator: the palm sits 2 cm behind the grasp point
STICK = 0.02  # approach stick drawn behind the palm (display only)
CLASS_COLOURS = {0: ("collision", "#d62728"), 1: ("low quality", "#ff9f1c"), 2: ("feasible", "#2ca02c")}
SOURCE_COLOURS = {0: ("raw cloud", "#1f77b4"), 1: ("inpainted cloud", "#e377c2")}
SCORE_RANGE = (-1.0, 1.0)  # GtG 2.0 scores: -1 collision, -0.5 low quality, 0..1 feasible
SCORE_CMAP = "RdYlGn"


def gripper_outlines(grasps: GraspArray) -> np.ndarray:
    """(N, 6, 3) polyline per grasp: left tip, left base, right base, right tip, then base centre, stick end."""
    w = grasps.widths.astype(np.float64)
    d = grasps.depths.astype(np.float64)
    n = len(grasps)
    local = np.zeros((n, 6, 3))
    local[:, 0, :2] = np.c_[d, -w / 2]
    local[:, 1, :2] = np.c_[np.full(n, -DEPTH_BASE), -w / 2]
    local[:, 2, :2] = np.c_[np.full(n, -DEPTH_BASE), w / 2]
    local[:, 3, :2] = np.c_[d, w / 2]
    local[:, 4, 0] = -DEPTH_BASE
    local[:, 5, 0] = -DEPTH_BASE - STICK
    R = grasps.rotations.astype(np.float64)
    return np.einsum("nij,nkj->nki", R, local) + grasps.translations.astype(np.float64)[:, None]


def project(points: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(..., 2) pixel (column, row) of camera-frame points; NaN for points at or behind the camera."""
    p = np.asarray(points, np.float64)
    z = p[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = K[0, 0] * p[..., 0] / z + K[0, 2]
        v = K[1, 1] * p[..., 1] / z + K[1, 2]
    uv = np.stack([u, v], axis=-1)
    uv[z <= 1e-6] = np.nan
    return uv


def _colouring(color_by, values, n):
    """(RGBA (n, 4), legend handles or None, ScalarMappable or None, extra title text)."""
    import matplotlib.pyplot as plt
    from matplotlib.colors import Normalize, to_rgba

    if color_by not in (None, "class", "score", "source"):
        raise ValueError(f"color_by must be None, 'class', 'score' or 'source', got {color_by!r}")
    if color_by is None or values is None:
        return np.tile(to_rgba("#d62728"), (n, 1)), None, None, ""
    values = np.asarray(values)
    if color_by == "score":
        norm = Normalize(*SCORE_RANGE)
        cmap = plt.get_cmap(SCORE_CMAP)
        sm = plt.cm.ScalarMappable(norm=norm, cmap=cmap)
        return cmap(norm(np.clip(values, *SCORE_RANGE))), None, sm, ""
    table = {"class": CLASS_COLOURS, "source": SOURCE_COLOURS}.get(color_by)
    if table is None:
        raise ValueError(f"color_by must be None, 'class', 'score' or 'source', got {color_by!r}")
    codes = values.astype(np.int64)
    rgba = np.array([to_rgba(table.get(int(c), ("?", "#7f7f7f"))[1]) for c in range(max(table) + 2)])
    cols = rgba[np.clip(codes, 0, len(rgba) - 1)]
    return cols, table, None, ""


def _legend(ax, table, all_values, drawn_values):
    from matplotlib.lines import Line2D

    allv = np.asarray(all_values).astype(np.int64)
    handles = []
    for code, (name, colour) in table.items():
        k = int((allv == code).sum())
        share = k / max(len(allv), 1)
        handles.append(Line2D([], [], color=colour, lw=2.5,
                              label=f"{name}: {share:.0%} of all ({k}), {int((np.asarray(drawn_values) == code).sum())} drawn"))
    ax.legend(handles=handles, loc="upper right", fontsize=8, framealpha=0.85)


def plot_grasps(path: str | Path, grasps: GraspArray, *, rgb: np.ndarray | None = None, K: np.ndarray | None = None,
                points: np.ndarray | None = None, select: np.ndarray | None = None, color_by: str | None = None,
                values: np.ndarray | None = None, title: str = "", max_points: int = 30000, seed: int = 0) -> Path:
    """Write a PNG of the grasps `select` (row indices; default all) drawn on the image (rgb + K) or on the
    cloud `points`; colours from `values` (one per grasp of `grasps`) by `color_by`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.patheffects as pe
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    n_all = len(grasps)
    sel = np.arange(n_all) if select is None else np.asarray(select, np.int64)
    g = grasps[sel] if len(sel) else GraspArray.empty()
    vals_all = None if values is None else np.asarray(values)
    if vals_all is not None and len(vals_all) != n_all:
        raise ValueError(f"{len(vals_all)} colour values for {n_all} grasps")
    cols, table, sm, _ = _colouring(color_by, None if vals_all is None else vals_all[sel], len(sel))
    lines = gripper_outlines(g) if len(g) else np.zeros((0, 6, 3))
    drawn = f"{len(sel)} of {n_all} drawn"
    halo = [pe.Stroke(linewidth=2.6, foreground="black", alpha=0.6), pe.Normal()]
    path = Path(path)
    if rgb is not None and K is not None:
        K = np.asarray(K, np.float64)
        H, W = rgb.shape[:2]
        uv = project(lines, K)
        fig, ax = plt.subplots(figsize=(11, 6.6), dpi=100)
        ax.imshow(rgb)
        ok = np.isfinite(uv).all(axis=(1, 2))
        segs = [s for s in uv[ok][:, :4]] + [s for s in uv[ok][:, 4:]]
        c = np.concatenate([cols[ok], cols[ok]]) if ok.any() else np.zeros((0, 4))
        lc = LineCollection(segs, colors=c, linewidths=1.4)
        lc.set_path_effects(halo)
        ax.add_collection(lc)
        if ok.any():  # crop to the grasps (plus a margin) so the objects stay recognisable
            pts = uv[ok].reshape(-1, 2)
            lo = np.maximum(np.nanmin(pts, axis=0) - 60, 0)
            hi = np.minimum(np.nanmax(pts, axis=0) + 60, [W, H])
            if (hi - lo).min() > 40:
                ax.set_xlim(lo[0], hi[0])
                ax.set_ylim(hi[1], lo[1])
        ax.set_axis_off()
        axes = [ax]
    else:
        rng = np.random.default_rng(seed)
        pts = np.zeros((0, 3)) if points is None else np.asarray(points, np.float64).reshape(-1, 3)
        if len(pts) > max_points:
            pts = pts[rng.choice(len(pts), max_points, replace=False)]
        fig, axes = plt.subplots(1, 2, figsize=(12, 6), dpi=100)
        for ax, (i, j), name in ((axes[0], (0, 1), "top view (x right, y down)"), (axes[1], (0, 2), "side view (x, z)")):
            if len(pts):
                ax.scatter(pts[:, i], pts[:, j], c="0.55", s=0.3, linewidths=0)
            segs = [s for s in lines[:, :4][:, :, [i, j]]] + [s for s in lines[:, 4:][:, :, [i, j]]]
            lc = LineCollection(segs, colors=np.concatenate([cols, cols]) if len(cols) else None, linewidths=1.1)
            lc.set_path_effects(halo)
            ax.add_collection(lc)
            ax.set_aspect("equal")
            ax.autoscale_view()
            ax.invert_yaxis()
            ax.set_title(name, fontsize=9)
            ax.set_xlabel("x [m] (camera)")
            ax.set_ylabel("y [m] (camera)" if j == 1 else "z [m] (camera)")
    if table is not None:
        _legend(axes[0], table, vals_all, vals_all[sel])
    if sm is not None:
        cb = fig.colorbar(sm, ax=axes, fraction=0.03, pad=0.01)
        cb.set_label(f"score (fixed scale {SCORE_RANGE[0]:g}..{SCORE_RANGE[1]:g})")
        if vals_all is not None and len(vals_all):
            drawn += f"; scores {float(np.min(vals_all)):.3f}..{float(np.max(vals_all)):.3f}"
    fig.suptitle(f"{title} — {drawn}" if title else drawn, fontsize=11)
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)
    return path


def plot_candidates(points: np.ndarray, grasps: GraspArray, path: str | Path, max_grasps: int = 80,
                    max_points: int = 30000, seed: int = 0, title: str = "", rgb: np.ndarray | None = None,
                    K: np.ndarray | None = None, color_by: str | None = None, values=None) -> Path:
    """Candidates PNG: a seeded random sample of up to `max_grasps` grasps on the image (rgb + K) or cloud."""
    rng = np.random.default_rng(seed)
    sel = np.sort(rng.choice(len(grasps), min(max_grasps, len(grasps)), replace=False)) if len(grasps) else []
    return plot_grasps(path, grasps, rgb=rgb, K=K, points=points, select=np.asarray(sel, np.int64),
                       color_by=color_by, values=values, title=title, max_points=max_points, seed=seed)
