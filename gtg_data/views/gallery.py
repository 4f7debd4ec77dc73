"""Grasp galleries: one PNG close-up per grasp (the points in the gripper frame, the gripper's boxes,
three orthogonal views, label and mu in the caption, a colour legend under the views) for K grasps per
label class or confusion cell, and an index.html laying them out in a grid with their captions.

The points drawn are the scene points that decide the label (the relabeller's voxelised models and table,
within the grasped object's workspace as the gripper's rule has it): circled magenta inside a gripper box
(a collision), blue between the jaws, light grey around. A store
unit's close-ups add the graph nodes the network sees (+ markers) when the dataset root is at hand."""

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


@dataclass(frozen=True, kw_only=True)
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
    point_emphasis: np.ndarray | None = None  # (M,) bool: circled and on top (points inside a gripper box)
    nodes: np.ndarray | None = None  # (K, 3) graph nodes in the gripper frame, drawn as + markers
    node_colors: np.ndarray | None = None  # (K, 4)
    legend: tuple = ()  # ((label, RGBA, kind "box" | "point" | "circled" | "node"), ...) drawn under the views


def grasp_box_bounds(grasps: GraspArray, gripper) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(lo (N,B,3), hi (N,B,3), inner (N,6)) of the gripper boxes of each grasp, gripper frame."""
    c, s = gripper_boxes(grasps, gripper)
    return c - s / 2, c + s / 2, inner_bounds(grasps, gripper)


def crop_to_gripper(q: np.ndarray, lo: np.ndarray, hi: np.ndarray, *, margin: float = CROP_MARGIN) -> np.ndarray:
    """Mask of gripper-frame points q within margin of the boxes' joint bounding box."""
    a, b = lo.min(axis=0) - margin, hi.max(axis=0) + margin
    return np.all((q >= a) & (q <= b), axis=1)


def scene_point_colours(q: np.ndarray, lo: np.ndarray, hi: np.ndarray, *, inner: np.ndarray):
    """(colours (M, 4), in a gripper box (M,) bool) of gripper-frame scene points: magenta inside a box of the
    gripper (strict bounds, as the collision test), blue between the jaws, light grey around."""
    in_box = np.any(np.all((q[:, None] > lo[None]) & (q[:, None] < hi[None]), axis=2), axis=1)
    in_inner = np.all((q > inner[0::2]) & (q < inner[1::2]), axis=1)
    colors = np.tile(np.asarray(cm.POINT_AROUND_COLOR), (len(q), 1))
    colors[in_inner] = cm.NODE_COLORS[0]
    colors[in_box] = cm.POINT_IN_BOX_COLOR
    return colors, in_box


def _legend_handles(entries):
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    out = []
    for label, c, kind in entries:
        if kind == "box":
            out.append(Patch(facecolor="none", edgecolor=c[:3], linewidth=1.6, label=label))
        elif kind == "circled":
            out.append(Line2D([], [], marker="o", ls="none", ms=6, mfc=c[:3], mec="black", mew=0.9, label=label))
        elif kind == "node":
            out.append(Line2D([], [], marker="+", ls="none", ms=6, color=c[:3], mew=1.2, label=label))
        else:
            out.append(Line2D([], [], marker="o", ls="none", ms=4, mfc=c[:3], mec="none", label=label))
    return out


def render_item(item: GalleryItem, path: Path) -> None:
    """Write one close-up PNG (three orthogonal views side by side, caption above, colour legend below)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle
    from matplotlib.ticker import MaxNLocator

    extra = 0.45 if item.legend else 0.0
    fig, axes = plt.subplots(1, 3, figsize=(PNG_SIZE_IN[0], PNG_SIZE_IN[1] + extra))
    lo_all = np.minimum(item.box_lo.min(axis=0), item.inner[0::2]) - CROP_MARGIN
    hi_all = np.maximum(item.box_hi.max(axis=0), item.inner[1::2]) + CROP_MARGIN
    for ax, (h, v, title) in zip(axes, VIEWS):
        if len(item.points):
            order = np.argsort(item.points[:, 3 - h - v])  # draw far points first (depth along the hidden axis)
            emph = np.zeros(len(item.points), bool) if item.point_emphasis is None else item.point_emphasis
            o = order[~emph[order]]
            ax.scatter(item.points[o, h], item.points[o, v], s=5, c=item.point_colors[o], linewidths=0)
            o = order[emph[order]]
            ax.scatter(item.points[o, h], item.points[o, v], s=30, c=item.point_colors[o], linewidths=0.9,
                       edgecolors="black", zorder=4)
        if item.nodes is not None and len(item.nodes):
            ax.scatter(item.nodes[:, h], item.nodes[:, v], s=14, marker="+", c=item.node_colors, linewidths=0.8,
                       zorder=3)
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
    h_in = PNG_SIZE_IN[1] + extra
    bottom = (0.17 * PNG_SIZE_IN[1] + extra) / h_in
    if item.legend:
        fig.legend(handles=_legend_handles(item.legend), loc="lower center", ncol=min(len(item.legend), 4),
                   fontsize=7, frameon=False, handletextpad=0.3, columnspacing=1.0)
    fig.subplots_adjust(left=0.07, right=0.985, bottom=bottom, top=1 - 0.16 * PNG_SIZE_IN[1] / h_in,
                        wspace=0.38)  # fixed: no tight_layout pass
    fig.savefig(path, dpi=PNG_DPI)
    plt.close(fig)


def write_index(out: Path, title: str, sections: list[tuple[str, list[GalleryItem]]], *, legend: list[tuple[str, tuple]],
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


def workspace_points(scene, object_id: int, gripper) -> np.ndarray:
    """The scene points (camera frame) the labeller tests for a grasp on object `object_id`: with the
    evaluator's "object_aabb" rule those strictly inside the object's AABB grown by the margin, else all."""
    pts, _ = scene.scene_points()
    if gripper.workspace_rule != "object_aabb":
        return pts
    idx = np.flatnonzero(scene.object_ids == int(object_id))
    if not len(idx):
        return pts[:0]
    box = scene.object_aabbs()[idx[0]]
    m = gripper.workspace_margin
    return pts[np.all((pts > box[0] - m) & (pts < box[1] + m), axis=1)]


def _unit_scene(store, key: str, root):
    """(SceneModel of a store unit's frame (the relabeller's voxelised models and table), "") or (None, why)
    when the dataset root (`root`, else the one the store recorded) cannot give it."""
    from pathlib import Path as _P

    from gtg_data.graspnet import GraspNetRoot
    from gtg_data.labels import LabelConfig, SceneModel
    from gtg_data.views.unit import parse_unit

    root = root or (store.meta.source or {}).get("root") or ""
    if not root or not _P(root).is_dir():
        return None, f"dataset root {root or '(not recorded)'} not found: give --root for the scene points"
    spec = parse_unit(key)
    voxel = (store.meta.pipeline_config or {}).get("label", {}).get("voxel_size", LabelConfig().voxel_size)
    try:
        fr = GraspNetRoot(root).scene(spec.scene).camera(spec.camera).frame(spec.frame)
        return SceneModel.from_frame(fr, GraspNetRoot(root), voxel_size=voxel), ""
    except Exception as exc:  # a root without this frame's models: the close-ups still show the nodes
        return None, f"scene points of {key} not readable from {root}: {exc}"


def gallery_from_store(store_url, unit, out, *, per_cell: int = 6, seed: int = 0, where: str | None = None,
                       root=None) -> dict:
    """K grasps per label class of one store unit: the scene points that decide the label (from the dataset
    root: `root`, else the one the store recorded; circled magenta in a gripper box, blue between the jaws,
    grey around) and the graph nodes the network sees (+, inside blue, outside grey), gripper frame."""
    from gtg_data.store import open_store
    from gtg_data.views.unit import load_unit, select_rows

    if per_cell < 0:
        raise ValueError(f"--per-cell must be >= 0, got {per_cell}")
    store = open_store(store_url)
    data = load_unit(store, unit)
    rows = select_rows(data.columns, len(data.grasps), where=where)
    cls = np.asarray(data.columns["cls"])
    rng = np.random.default_rng(seed)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    scene, why = _unit_scene(store, data.key, root)
    legend = _store_legend(scene is not None)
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
            nodes = np.asarray(graphs.node_xyz[a:b], np.float64)
            region = np.asarray(graphs.node_region[a:b])
            node_colors = np.array([cm.NODE_COLORS.get(int(x), cm.UNKNOWN_COLOR) for x in region]).reshape(-1, 4)
            c = data.columns
            part = c["part_name"][row] or "none"
            cap = (f"{data.key} #{int(row)}  {cname}  score {float(c['score'][row]):.3f}  mu_min "
                   f"{_fmt_mu(c['mu_min'][row])}  object {int(c['object_id'][row])}  part {part}  "
                   f"nodes {b - a} ({int(c['n_inside'][row])} in)")
            if scene is not None:
                from gtg_data.graphs.regions import to_gripper_frame

                pts = workspace_points(scene, int(c["object_id"][row]), data.gripper)
                q = to_gripper_frame(pts, g.rotations[j], g.translations[j]).astype(np.float64)
                q = q[crop_to_gripper(q, lo[j], hi[j])]
                colors, in_box = scene_point_colours(q, lo[j], hi[j], inner=inner[j])
                item = GalleryItem(section=cname, name=f"{cname}_{int(row):05d}.png", points=q, point_colors=colors, box_lo=lo[j], box_hi=hi[j], inner=inner[j],
                                   box_color=cm.CLASS_COLORS[code], highlight=int(c["part"][row]), caption=cap, point_emphasis=in_box,
                                   nodes=nodes, node_colors=node_colors, legend=legend)
            else:  # no dataset root: the graph nodes only
                item = GalleryItem(section=cname, name=f"{cname}_{int(row):05d}.png", points=nodes, point_colors=node_colors, box_lo=lo[j], box_hi=hi[j],
                                   inner=inner[j], box_color=cm.CLASS_COLORS[code], highlight=int(c["part"][row]), caption=cap, legend=legend)
            items.append(item)
        sections.append((cname, items))
    _render_all(out, sections)
    html_legend = [(n, cm.CLASS_COLORS[k]) for k, n in CLASS_NAMES.items()] + [(e[0], e[1]) for e in legend]
    what = ("points = the scene points that decide the label (circled: inside a gripper box), + = the graph nodes"
            if scene is not None else f"points = the graph nodes ({why})")
    index = write_index(out, f"gtg-data gallery: {data.key}", sections, legend=html_legend,
                        note=f"store {store.url}; {per_cell} per class; gripper {data.gripper.name}; {what}, gripper "
                        "frame; dashed = closing region")
    return _summary(out, index, sections)


def _store_legend(scene_points: bool) -> tuple:
    nodes = (("inside node", cm.NODE_COLORS[0], "node"), ("outside node", cm.NODE_COLORS[1], "node"))
    if not scene_points:
        nodes = tuple((n, c, "point") for n, c, _ in nodes)
        return (*nodes, ("colliding part", cm.HIGHLIGHT_COLOR, "box"))
    return (("point in a gripper box", cm.POINT_IN_BOX_COLOR, "circled"),
            ("point between the jaws", cm.NODE_COLORS[0], "point"), ("point around", cm.POINT_AROUND_COLOR, "point"),
            *nodes, ("colliding part", cm.HIGHLIGHT_COLOR, "box"))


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

    run = open_mismatch(folder, root=root)
    cell_of = run.cells
    picked = pick_per_cell(cell_of, per_cell=per_cell, seed=seed, wanted=cells)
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
                models[unit] = SceneModel.from_frame(fr, gn, voxel_size=voxel, cache=cache)
            pts = workspace_points(models[unit], int(c["object_id"][row]), run.gripper)
            q = to_gripper_frame(pts, g.rotations[j], g.translations[j]).astype(np.float64)
            q = q[crop_to_gripper(q, lo[j], hi[j])]
            colors, in_box = scene_point_colours(q, lo[j], hi[j], inner=inner[j])
            part = str(c["part"][row]) or "none"
            cap = (f"{cell}  s{unit[0]}/{unit[1]}/{unit[2]} object {int(c['object_id'][row])}  GraspNet mu "
                   f"{float(c['orig_mu'][row]):.2f}{' (scene collision)' if c['orig_collision'][row] else ''} -> "
                   f"{CLASS_NAMES.get(int(c['cls'][row]), '?')} score {float(c['score'][row]):.3f} mu_min "
                   f"{_fmt_mu(c['mu_min'][row])}  part {part}")
            items.append(GalleryItem(section=cell, name=f"{cell.replace('->', '_to_')}_{int(row):06d}.png", points=q, point_colors=colors, box_lo=lo[j],
                                     box_hi=hi[j], inner=inner[j], box_color=cm.cell_color(cell), highlight=int(c["part_index"][row]), caption=cap,
                                     point_emphasis=in_box, legend=(
                                         (f"gripper ({cell})", cm.cell_color(cell), "box"),
                                         ("first colliding part", cm.HIGHLIGHT_COLOR, "box"),
                                         ("point in a gripper box", cm.POINT_IN_BOX_COLOR, "circled"),
                                         ("point between the jaws", cm.NODE_COLORS[0], "point"),
                                         ("point around", cm.POINT_AROUND_COLOR, "point"))))
        sections.append((cell, items))
    _render_all(out, sections)
    legend = [(name, col) for name, col in cm.MISMATCH_CELLS.values()] + [
        ("point in a gripper box", cm.POINT_IN_BOX_COLOR), ("point between the jaws", cm.NODE_COLORS[0])]
    index = write_index(out, f"gtg-data gallery: mismatch {run.folder}", sections, legend=legend,
                        note=f"gripper {run.gripper.name}; {per_cell} per confusion cell (original validity -> recomputed "
                        "class); points = the relabeller's voxelised models and table in the gripper frame")
    return _summary(out, index, sections)
