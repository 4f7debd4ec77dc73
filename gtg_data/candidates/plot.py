"""PNG pictures of grasps (matplotlib, Agg backend): grippers drawn on the RGB image, or on the cloud.

Each grasp is GraspNet's gripper outline: fingers from x = -0.02 to x = depth at y = +-width/2, and a
2 cm stick behind the palm, in its rotation's x-y plane, drawn as a coloured line inside a black outline so
it stands out from any object. With an RGB image and its intrinsics the outlines are projected onto the
image, cropped to the workspace (the projected cloud `points`, which comes from the workspace mask, and the
drawn grasps), its colours muted so that no object has a gripper's colour; otherwise two orthographic views of the camera-frame cloud (top: x-y, side: x-z) are drawn.
The figure takes the crop's shape, so no part of the canvas is left blank. Colours:
  color_by="class"   label class (collision / low quality / feasible) in saturated colours, legend
                     (with each class's share of all) below the picture, never over a gripper
  color_by="score"   score over the range of the DRAWN grasps (score_scale="drawn", default; stated in the
                     colour bar and title), so that close scores still differ; score_scale="fixed": -1..1
  color_by="source"  raw or inpainted cloud (dual-cloud provenance), legend below the picture
  color_by=None      one colour
The title ends with "N of M drawn" and, coloured by score, the drawn grasps' score range.
`draw_grasps` builds the figure (for tests and callers that add to it); `plot_grasps` writes it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gtg_data.grasp import GraspArray

DEPTH_BASE = 0.02  # GraspNet evaluator: the palm sits 2 cm behind the grasp point
STICK = 0.02  # approach stick drawn behind the palm (display only)
# saturated colours (the image is shown muted), each inside a black outline
CLASS_COLOURS = {0: ("collision", "#ff1fce"), 1: ("low quality", "#fff200"), 2: ("feasible", "#00e5ff")}
SOURCE_COLOURS = {0: ("raw cloud", "#00e5ff"), 1: ("inpainted cloud", "#ff1fce")}
SCORE_RANGE = (-1.0, 1.0)  # GtG 2.0 scores: -1 collision, -0.5 low quality, 0..1 feasible (score_scale="fixed")
SCORE_CMAP = "cool"  # cyan (lowest drawn) .. magenta (highest): no object colour, bright on a black outline
OUTLINE = 4.2  # black outline width (pt) under a gripper's coloured line
LINE = 1.9
CROP_MARGIN = 24  # pixels around the workspace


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


def score_norm(values: np.ndarray, score_scale: str = "drawn") -> tuple[float, float]:
    """(low, high) of the score colour scale: the drawn scores' range ("drawn") or SCORE_RANGE ("fixed")."""
    if score_scale not in ("drawn", "fixed"):
        raise ValueError(f"score_scale must be 'drawn' or 'fixed', got {score_scale!r}")
    v = np.asarray(values, np.float64)
    v = v[np.isfinite(v)]
    if score_scale == "fixed" or not len(v):
        return SCORE_RANGE
    lo, hi = float(v.min()), float(v.max())
    if hi - lo < 1e-6:  # one score: a small symmetric window, one colour
        lo, hi = lo - 5e-4, hi + 5e-4
    return lo, hi


def grasp_colours(color_by, values, n, *, score_scale: str = "drawn"):
    """(RGBA (n, 4), legend table or None, ScalarMappable or None) of the drawn grasps."""
    import matplotlib.pyplot as plt
    from matplotlib.colors import Normalize, to_rgba

    if color_by not in (None, "class", "score", "source"):
        raise ValueError(f"color_by must be None, 'class', 'score' or 'source', got {color_by!r}")
    if color_by is None or values is None:
        return np.tile(to_rgba(CLASS_COLOURS[0][1]), (n, 1)), None, None
    values = np.asarray(values)
    if color_by == "score":
        norm = Normalize(*score_norm(values, score_scale))
        cmap = plt.get_cmap(SCORE_CMAP)
        sm = plt.cm.ScalarMappable(norm=norm, cmap=cmap)
        return cmap(norm(np.clip(values, norm.vmin, norm.vmax))), None, sm
    table = {"class": CLASS_COLOURS, "source": SOURCE_COLOURS}[color_by]
    codes = values.astype(np.int64)
    rgba = np.array([to_rgba(table.get(int(c), ("?", "#7f7f7f"))[1]) for c in range(max(table) + 2)])
    return rgba[np.clip(codes, 0, len(rgba) - 1)], table, None


def _legend(fig, ax, table, all_values, drawn_values):
    """Class/source legend below the picture (outside the axes: it never covers a gripper)."""
    import matplotlib.patheffects as pe
    from matplotlib.lines import Line2D

    allv = np.asarray(all_values).astype(np.int64)
    handles = []
    for code, (name, colour) in table.items():
        k = int((allv == code).sum())
        share = k / max(len(allv), 1)
        h = Line2D([], [], color=colour, lw=LINE + 1,
                   label=f"{name}: {share:.0%} of all ({k}), {int((np.asarray(drawn_values) == code).sum())} drawn")
        h.set_path_effects([pe.Stroke(linewidth=OUTLINE + 1, foreground="black"), pe.Normal()])
        handles.append(h)
    return fig.legend(handles=handles, loc="outside lower center", ncol=len(handles), fontsize=9, frameon=False)


def _crop(uv_grasps: np.ndarray, points: np.ndarray | None, K: np.ndarray, W: int, H: int):
    """(x0, x1, y0, y1) pixel window: the workspace (projected cloud, 0.2..99.8 percentiles) and the drawn
    grasps, plus a margin, inside the image; the whole image when neither is known."""
    boxes = []
    if points is not None and len(points):
        uv = project(np.asarray(points, np.float64).reshape(-1, 3), K)
        uv = uv[np.isfinite(uv).all(axis=1)]
        if len(uv):
            boxes.append(np.r_[np.percentile(uv, 0.2, axis=0), np.percentile(uv, 99.8, axis=0)])
    g = uv_grasps.reshape(-1, 2)
    g = g[np.isfinite(g).all(axis=1)]
    if len(g):
        boxes.append(np.r_[g.min(axis=0), g.max(axis=0)])
    if not boxes:
        return 0.0, float(W), 0.0, float(H)
    b = np.array(boxes)
    x0, y0 = np.maximum(b[:, :2].min(axis=0) - CROP_MARGIN, 0)
    x1, y1 = np.minimum(b[:, 2:].max(axis=0) + CROP_MARGIN, [W, H])
    if x1 - x0 < 40 or y1 - y0 < 40:
        return 0.0, float(W), 0.0, float(H)
    return float(x0), float(x1), float(y0), float(y1)


def muted(rgb: np.ndarray, saturation: float = 0.3, lighten: float = 0.2) -> np.ndarray:
    """The image with its colours muted (saturation kept at `saturation`, blended `lighten` towards white):
    the objects stay recognisable, and the grippers' saturated colours are no object's colour."""
    img = np.asarray(rgb)
    f = img[..., :3].astype(np.float32) / (255.0 if img.dtype == np.uint8 else 1.0)
    grey = (f @ np.array([0.299, 0.587, 0.114], np.float32))[..., None]
    out = grey + saturation * (f - grey)
    return np.clip(lighten + (1.0 - lighten) * out, 0.0, 1.0)


def _add_grippers(ax, segs_by_grasp: np.ndarray, cols: np.ndarray, order: np.ndarray) -> None:
    """Outlined grippers (black outline, coloured line), drawn in `order` (the last on top)."""
    import matplotlib.patheffects as pe
    from matplotlib.collections import LineCollection

    if not len(order):
        return
    s = segs_by_grasp[order]
    c = cols[order]
    segs = [x for pair in zip(s[:, :4], s[:, 4:]) for x in pair]
    lc = LineCollection(segs, colors=np.repeat(c, 2, axis=0), linewidths=LINE, capstyle="round", joinstyle="round")
    lc.set_path_effects([pe.Stroke(linewidth=OUTLINE, foreground="black", alpha=0.9), pe.Normal()])
    ax.add_collection(lc)


def draw_grasps(grasps: GraspArray, *, rgb: np.ndarray | None = None, K: np.ndarray | None = None,
                points: np.ndarray | None = None, select: np.ndarray | None = None, color_by: str | None = None,
                values: np.ndarray | None = None, title: str = "", max_points: int = 30000, seed: int = 0,
                score_scale: str = "drawn", width_in: float = 10.0, background_saturation: float = 0.3):
    """The matplotlib Figure of the grasps `select` (row indices; default all) on the image (rgb + K) or on
    the cloud `points`; colours from `values` (one per grasp of `grasps`) by `color_by`. The image is shown
    with its colours muted to `background_saturation` (1 keeps them)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n_all = len(grasps)
    sel = np.arange(n_all) if select is None else np.asarray(select, np.int64)
    g = grasps[sel] if len(sel) else GraspArray.empty()
    vals_all = None if values is None else np.asarray(values)
    if vals_all is not None and len(vals_all) != n_all:
        raise ValueError(f"{len(vals_all)} colour values for {n_all} grasps")
    drawn_vals = None if vals_all is None else vals_all[sel]
    cols, table, sm = grasp_colours(color_by, drawn_vals, len(sel), score_scale=score_scale)
    lines = gripper_outlines(g) if len(g) else np.zeros((0, 6, 3))
    # draw order: by score, best last (on top); else as given
    order = np.argsort(drawn_vals, kind="stable") if color_by == "score" and drawn_vals is not None else \
        np.arange(len(sel))
    drawn = f"{len(sel)} of {n_all} drawn"
    if sm is not None and len(sel):
        lo, hi = float(np.nanmin(drawn_vals)), float(np.nanmax(drawn_vals))
        drawn += f", scores {lo:.3f}..{hi:.3f}"
    if rgb is not None and K is not None:
        K = np.asarray(K, np.float64)
        H, W = rgb.shape[:2]
        uv = project(lines, K)
        ok = np.isfinite(uv).all(axis=(1, 2))
        x0, x1, y0, y1 = _crop(uv[ok], points, K, W, H)
        aspect = (y1 - y0) / (x1 - x0)
        extra = 0.9 if sm is None else 0.5  # legend row / title room
        fig = plt.figure(figsize=(width_in + (1.0 if sm is not None else 0.0), width_in * aspect + extra),
                         dpi=100, layout="constrained")
        ax = fig.add_subplot()
        ax.imshow(muted(rgb, background_saturation) if background_saturation < 1 else rgb)
        _add_grippers(ax, uv, cols, order[ok[order]])
        ax.set_xlim(x0, x1)
        ax.set_ylim(y1, y0)
        ax.set_axis_off()
        axes = [ax]
    else:
        rng = np.random.default_rng(seed)
        pts = np.zeros((0, 3)) if points is None else np.asarray(points, np.float64).reshape(-1, 3)
        if len(pts) > max_points:
            pts = pts[rng.choice(len(pts), max_points, replace=False)]
        fig, axes = plt.subplots(1, 2, figsize=(12, 6), dpi=100, layout="constrained")
        for ax, (i, j), name in ((axes[0], (0, 1), "top view (x right, y down)"), (axes[1], (0, 2), "side view (x, z)")):
            if len(pts):
                ax.scatter(pts[:, i], pts[:, j], c="0.6", s=0.3, linewidths=0)
            _add_grippers(ax, lines[:, :, [i, j]], cols, order)
            ax.set_aspect("equal")
            ax.autoscale_view()
            ax.invert_yaxis()
            ax.set_title(name, fontsize=9)
            ax.set_xlabel("x [m] (camera)")
            ax.set_ylabel("y [m] (camera)" if j == 1 else "z [m] (camera)")
    if table is not None:
        _legend(fig, axes[0], table, vals_all, drawn_vals)
    if sm is not None:
        cb = fig.colorbar(sm, ax=axes, fraction=0.04, pad=0.01, aspect=30)
        lo, hi = sm.norm.vmin, sm.norm.vmax
        cb.set_label(f"score, colour over the drawn grasps' range {lo:.3f}..{hi:.3f}" if score_scale == "drawn"
                     else f"score (fixed scale {lo:g}..{hi:g})")
    fig.suptitle(f"{title} — {drawn}" if title else drawn, fontsize=11)
    return fig


def plot_grasps(path: str | Path, grasps: GraspArray, **kw) -> Path:
    """Write the PNG of draw_grasps(grasps, **kw) (same keyword options) to `path`."""
    import matplotlib.pyplot as plt

    fig = draw_grasps(grasps, **kw)
    path = Path(path)
    fig.savefig(path)
    plt.close(fig)
    return path


def spread_sample(grasps: GraspArray, k: int, *, seed: int = 0, classes: np.ndarray | None = None) -> np.ndarray:
    """Row indices of up to k grasps spread over the scene: farthest-point sampling on the grasp centres
    (seeded start), per class in proportion to its share when `classes` is given (every present class gets
    at least one), so that the drawn grippers overlap little. Sorted."""
    n = len(grasps)
    if n <= k:
        return np.arange(n)
    t = grasps.translations.astype(np.float64)
    rng = np.random.default_rng(seed)
    groups = [np.arange(n)] if classes is None else [np.flatnonzero(classes == c) for c in np.unique(classes)]
    quota = [len(gr) for gr in groups]
    share = np.maximum(1, np.floor(k * np.asarray(quota) / n)).astype(int)
    while share.sum() > k:
        share[np.argmax(share)] -= 1
    while share.sum() < k and (share < quota).any():
        share[np.argmax(np.where(share < quota, np.asarray(quota) - share, -1))] += 1
    out = []
    for gr, m in zip(groups, share):
        m = min(int(m), len(gr))
        pick = [int(rng.integers(len(gr)))]
        d = np.linalg.norm(t[gr] - t[gr[pick[0]]], axis=1)
        for _ in range(m - 1):  # k is small (tens): a loop over picks, vectorised over candidates
            nxt = int(np.argmax(d))
            pick.append(nxt)
            d = np.minimum(d, np.linalg.norm(t[gr] - t[gr[nxt]], axis=1))
        out.append(gr[pick])
    return np.sort(np.concatenate(out))


def plot_candidates(points: np.ndarray, grasps: GraspArray, path: str | Path, *, max_grasps: int = 40,
                    max_points: int = 30000, seed: int = 0, title: str = "", rgb: np.ndarray | None = None,
                    K: np.ndarray | None = None, color_by: str | None = None, values=None) -> Path:
    """Candidates PNG: up to `max_grasps` grasps spread over the scene (spread_sample; per class in
    proportion when coloured by class or source) on the image (rgb + K) or cloud."""
    classes = None if values is None or color_by not in ("class", "source") else np.asarray(values)
    sel = spread_sample(grasps, int(max_grasps), seed=seed, classes=classes)
    return plot_grasps(path, grasps, rgb=rgb, K=K, points=points, select=sel, color_by=color_by, values=values,
                       title=title, max_points=max_points, seed=seed)
