"""Grasp galleries: one PNG close-up per grasp (the points in the gripper frame, the gripper's boxes,
three orthogonal views, label and mu in the caption) for K grasps per label class or confusion cell,
and an index.html laying them out in a grid with their captions."""

from __future__ import annotations

import html
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gtg_data.grasp import GraspArray
from gtg_data.label_classes import CLASS_NAMES
from gtg_data.views import colors as cm
from gtg_data.views.boxes import gripper_boxes, inner_bounds

# (horizontal axis, vertical axis, title) of the three views, gripper frame: x approach, y closing, z height
VIEWS = ((0, 1, "top (x-y)"), (0, 2, "side (x-z)"), (1, 2, "front (y-z)"))
AXIS = "xyz"
CROP_MARGIN = 0.02  # points within this distance of the gripper's bounding box are drawn (metres)
PNG_DPI = 80
PNG_SIZE_IN = (9.0, 3.3)


@dataclass
class GalleryItem:
    """One close-up: gripper-frame points with colours, the grasp's boxes, caption, section."""

    section: str
    name: str
    points: np.ndarray  # (M, 3) gripper frame
    point_colors: np.ndarray  # (M, 4)
    box_lo: np.ndarray  # (B, 3)
    box_hi: np.ndarray  # (B, 3)
    inner: np.ndarray  # (6,) bounds of the closing region
    box_color: tuple
    highlight: int  # box index drawn in the highlight colour, -1 none
    caption: str
    point_emphasis: np.ndarray | None = None  # (M,) bool: drawn larger and on top (points inside a gripper box)


def grasp_box_bounds(grasps: GraspArray, gripper) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(lo (N,B,3), hi (N,B,3), inner (N,6)) of the gripper boxes of each grasp, gripper frame."""
    c, s = gripper_boxes(grasps, gripper)
    return c - s / 2, c + s / 2, inner_bounds(grasps, gripper)


def crop_to_gripper(q: np.ndarray, lo: np.ndarray, hi: np.ndarray, margin: float = CROP_MARGIN) -> np.ndarray:
    """Mask of gripper-frame points q within margin of the boxes' joint bounding box."""
    a, b = lo.min(axis=0) - margin, hi.max(axis=0) + margin
    return np.all((q >= a) & (q <= b), axis=1)


def render_item(item: GalleryItem, path: Path) -> None:
    """Write one close-up PNG (three orthogonal views side by side, caption below)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle
    from matplotlib.ticker import MaxNLocator

    fig, axes = plt.subplots(1, 3, figsize=PNG_SIZE_IN)
    lo_all = np.minimum(item.box_lo.min(axis=0), item.inner[0::2]) - CROP_MARGIN
    hi_all = np.maximum(item.box_hi.max(axis=0), item.inner[1::2]) + CROP_MARGIN
    for ax, (h, v, title) in zip(axes, VIEWS):
        if len(item.points):
            order = np.argsort(item.points[:, 3 - h - v])  # draw far points first (depth along the hidden axis)
            emph = np.zeros(len(item.points), bool) if item.point_emphasis is None else item.point_emphasis
            o = order[~emph[order]]
            ax.scatter(item.points[o, h], item.points[o, v], s=5, c=item.point_colors[o], linewidths=0)
            o = order[emph[order]]
            ax.scatter(item.points[o, h], item.points[o, v], s=16, c=item.point_colors[o], linewidths=0.5,
                       edgecolors="black", zorder=3)
        for b in range(len(item.box_lo)):
            hl = b == item.highlight
            col = cm.HIGHLIGHT_COLOR if hl else item.box_color
            ax.add_patch(Rectangle((item.box_lo[b, h], item.box_lo[b, v]), item.box_hi[b, h] - item.box_lo[b, h],
                                   item.box_hi[b, v] - item.box_lo[b, v], fill=False, edgecolor=col[:3],
                                   linewidth=2.2 if hl else 1.4))
        ib = item.inner
        ax.add_patch(Rectangle((ib[2 * h], ib[2 * v]), ib[2 * h + 1] - ib[2 * h], ib[2 * v + 1] - ib[2 * v],
                               fill=False, edgecolor=(0.2, 0.2, 0.2), linewidth=0.8, linestyle="--"))
        ax.set_xlim(lo_all[h], hi_all[h])
        ax.set_ylim(lo_all[v], hi_all[v])
        ax.set_aspect("equal")
        ax.set_title(title, fontsize=9)
        ax.set_xlabel(f"{AXIS[h]} (m)", fontsize=8)
        ax.set_ylabel(f"{AXIS[v]} (m)", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.xaxis.set_major_locator(MaxNLocator(4))
        ax.yaxis.set_major_locator(MaxNLocator(4))
    fig.suptitle(item.caption, fontsize=9)
    fig.subplots_adjust(left=0.07, right=0.985, bottom=0.17, top=0.84, wspace=0.38)  # fixed: no tight_layout pass
    fig.savefig(path, dpi=PNG_DPI)
    plt.close(fig)


def write_index(out: Path, title: str, sections: list[tuple[str, list[GalleryItem]]], legend: list[tuple[str, tuple]],
                note: str = "") -> Path:
    """index.html: one grid per section, each PNG with its caption; a colour legend on top."""
    rows = [f"<h1>{html.escape(title)}</h1>"]
    if note:
        rows.append(f"<p>{html.escape(note)}</p>")
    rows.append('<p class="legend">' + " ".join(
        f'<span style="background:rgb({int(255 * c[0])},{int(255 * c[1])},{int(255 * c[2])})">&nbsp;&nbsp;&nbsp;</span> '
        f"{html.escape(name)}" for name, c in legend) + "</p>")
    for name, items in sections:
        rows.append(f"<h2>{html.escape(name)} ({len(items)})</h2>")
        if not items:
            rows.append("<p>none in this selection</p>")
            continue
        rows.append('<div class="grid">')
        for it in items:
            rows.append(f'<figure><img src="{html.escape(it.name)}" alt="{html.escape(it.caption)}">'
                        f"<figcaption>{html.escape(it.caption)}</figcaption></figure>")
        rows.append("</div>")
    style = ("body{font-family:sans-serif;margin:1em} .grid{display:grid;grid-template-columns:repeat(auto-fill,"
             "minmax(480px,1fr));gap:8px} figure{margin:0;border:1px solid #ccc;padding:4px} img{width:100%} "
             "figcaption{font-size:12px} .legend span{display:inline-block;margin-left:1em}")
    doc = (f"<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>{html.escape(title)}</title>"
           f"<style>{style}</style></head><body>\n" + "\n".join(rows) + "\n</body></html>\n")
    path = out / "index.html"
    path.write_text(doc)
    return path


def _render_all(out: Path, sections: list[tuple[str, list[GalleryItem]]]) -> None:
    from gtg_data.progress import progress

    items = [it for _, its in sections for it in its]
    for it in progress(items, total=len(items), desc="gallery", unit="png"):
        render_item(it, out / it.name)


def _fmt_mu(mu) -> str:
    mu = float(mu)
    return "inf" if not np.isfinite(mu) else f"{mu:.3f}"


def gallery_from_store(store_url, unit, out, *, per_cell: int = 6, seed: int = 0, where: str | None = None) -> dict:
    """K grasps per label class of one store unit: graph nodes (inside blue, outside grey) in the gripper frame."""
    from gtg_data.store import open_store
    from gtg_data.views.unit import load_unit, select_rows

    if per_cell < 0:
        raise ValueError(f"--per-cell must be >= 0, got {per_cell}")
    store = open_store(store_url)
    data = load_unit(store, unit)
    rows = select_rows(data.columns, len(data.grasps), where)
    cls = np.asarray(data.columns["cls"])
    rng = np.random.default_rng(seed)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    sections = []
    for code, cname in CLASS_NAMES.items():
        r = rows[cls[rows] == code]
        if len(r) > per_cell:
            r = np.sort(rng.choice(r, size=per_cell, replace=False))
        g = GraspArray(data.grasps.array[r])
        lo, hi, inner = grasp_box_bounds(g, data.gripper)
        graphs = data.graphs(r)
        ptr = np.asarray(graphs.node_ptr)
        items = []
        for j, row in enumerate(r):
            a, b = int(ptr[j]), int(ptr[j + 1])
            q = np.asarray(graphs.node_xyz[a:b], np.float64)
            region = np.asarray(graphs.node_region[a:b])
            colors = np.array([cm.NODE_COLORS.get(int(x), cm.UNKNOWN_COLOR) for x in region]).reshape(-1, 4)
            c = data.columns
            part = c["part_name"][row] or "none"
            cap = (f"{data.key} #{int(row)}  {cname}  score {float(c['score'][row]):.3f}  mu_min "
                   f"{_fmt_mu(c['mu_min'][row])}  object {int(c['object_id'][row])}  part {part}  "
                   f"nodes {b - a} ({int(c['n_inside'][row])} in)")
            items.append(GalleryItem(cname, f"{cname}_{int(row):05d}.png", q, colors, lo[j], hi[j], inner[j],
                                     cm.CLASS_COLORS[code], int(c["part"][row]), cap))
        sections.append((cname, items))
    _render_all(out, sections)
    legend = [(n, cm.CLASS_COLORS[k]) for k, n in CLASS_NAMES.items()] + [
        ("inside node", cm.NODE_COLORS[0]), ("outside node", cm.NODE_COLORS[1]), ("colliding part", cm.HIGHLIGHT_COLOR)]
    index = write_index(out, f"gtg-data gallery: {data.key}", sections, legend,
                        f"store {store.url}; {per_cell} per class; gripper {data.gripper.name}; points = the graph "
                        "nodes in the gripper frame; dashed = closing region")
    return _summary(out, index, sections)


def _summary(out: Path, index: Path, sections) -> dict:
    s = {"out": str(out), "index": str(index), "sections": {name: [it.name for it in its] for name, its in sections}}
    (out / "gallery.json").write_text(json.dumps({**s, "captions": {it.name: it.caption for _, its in sections
                                                                     for it in its}}, indent=2) + "\n")
    return s


def gallery_from_mismatch(folder, out, *, per_cell: int = 6, seed: int = 0, root=None,
                          cells=cm.MISMATCH_CELL_NAMES) -> dict:
    """K grasps per confusion cell of a mismatch run: the relabeller's scene points (voxelised models and
    table) in the gripper frame: magenta inside a collision box, blue between the jaws, grey around."""
    from gtg_data.graphs.regions import to_gripper_frame
    from gtg_data.graspnet import GraspNetRoot
    from gtg_data.labels import LabelConfig, SceneModel
    from gtg_data.views.mismatch import expand_rows, open_mismatch, pick_per_cell

    run = open_mismatch(folder, root)
    cell_of = run.cells
    picked = pick_per_cell(cell_of, per_cell, seed, cells)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    gn = GraspNetRoot(run.root)
    voxel = run.summary.get("label_config", {}).get("voxel_size", LabelConfig().voxel_size)
    models: dict = {}
    cache: dict = {}
    c = run.columns
    sections = []
    for cell in cells:
        r = picked[cell]
        g = expand_rows(run, r)
        lo, hi, inner = grasp_box_bounds(g, run.gripper)
        items = []
        for j, row in enumerate(r):
            unit = (int(c["scene"][row]), str(c["camera"][row]), int(c["frame"][row]))
            if unit not in models:
                fr = gn.scene(unit[0]).camera(unit[1]).frame(unit[2])
                models[unit] = SceneModel.from_frame(fr, gn, voxel_size=voxel, cache=cache).scene_points()[0]
            q = to_gripper_frame(models[unit], g.rotations[j], g.translations[j]).astype(np.float64)
            q = q[crop_to_gripper(q, lo[j], hi[j])]
            in_box = np.any(np.all((q[:, None] > lo[j][None]) & (q[:, None] < hi[j][None]), axis=2), axis=1)
            ib = inner[j]
            in_inner = np.all((q > ib[0::2]) & (q < ib[1::2]), axis=1)
            colors = np.tile(np.asarray(cm.NODE_COLORS[1]), (len(q), 1))
            colors[in_inner] = cm.NODE_COLORS[0]
            colors[in_box] = cm.POINT_IN_BOX_COLOR
            part = str(c["part"][row]) or "none"
            cap = (f"{cell}  s{unit[0]}/{unit[1]}/{unit[2]} object {int(c['object_id'][row])}  GraspNet mu "
                   f"{float(c['orig_mu'][row]):.2f}{' (scene collision)' if c['orig_collision'][row] else ''} -> "
                   f"{CLASS_NAMES.get(int(c['cls'][row]), '?')} score {float(c['score'][row]):.3f} mu_min "
                   f"{_fmt_mu(c['mu_min'][row])}  part {part}")
            items.append(GalleryItem(cell, f"{cell.replace('->', '_to_')}_{int(row):06d}.png", q, colors, lo[j],
                                     hi[j], inner[j], cm.cell_color(cell), int(c["part_index"][row]), cap,
                                     point_emphasis=in_box))
        sections.append((cell, items))
    _render_all(out, sections)
    legend = [(name, col) for name, col in cm.MISMATCH_CELLS.values()] + [
        ("point in a gripper box", cm.POINT_IN_BOX_COLOR), ("point between the jaws", cm.NODE_COLORS[0])]
    index = write_index(out, f"gtg-data gallery: mismatch {run.folder}", sections, legend,
                        f"gripper {run.gripper.name}; {per_cell} per confusion cell (original validity -> recomputed "
                        "class); points = the relabeller's voxelised models and table in the gripper frame")
    return _summary(out, index, sections)
