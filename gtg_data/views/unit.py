"""One store unit for inspection: its candidates, labels and graphs, row selection (--where / --top /
--sample), and `view_unit` writing them into a Foxglove MCAP (cloud, gripper boxes, graphs, models, /tf)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gtg_data.formats import VIEW
from gtg_data.grasp import GraspArray
from gtg_data.views.where import evaluate_where

LABEL_NAMES = ("score", "cls", "mu_min", "object_id", "collision", "empty", "part")
GRAPH_NAMES = ("n_inside", "num_nodes")
VIEW_VERSION = VIEW.version  # gtg_data/formats.py
MAX_GRAPHS = 500  # graph entities drawn at most (each up to 140 spheres + its kNN edges), keeps files small


def parse_unit(text: str):
    """A UnitSpec from "SCENE/CAMERA/FRAME" (e.g. 0/kinect/0) or a unit key (s0000_kinect_f0000)."""
    from gtg_data.store import UnitSpec

    parts = str(text).split("/")
    if len(parts) == 3:
        try:
            return UnitSpec(int(parts[0]), parts[1], int(parts[2]))
        except ValueError as exc:
            raise ValueError(f"--unit {text!r}: {exc}") from None
    try:
        return UnitSpec.parse(str(text))
    except ValueError:
        raise ValueError(f"--unit {text!r} is not SCENE/CAMERA/FRAME (e.g. 0/kinect/0) or a unit key "
                         "(s0000_kinect_f0000)") from None


def store_gripper(store):
    """The Gripper a store was labelled with (its metadata holds a built-in name or the full definition)."""
    from gtg_data.labels import load_gripper
    from gtg_data.labels.gripper import gripper_from_dict

    g = store.meta.gripper
    if isinstance(g, dict):
        return gripper_from_dict(g, f"{store.url}/gtg_meta.json gripper")
    return load_gripper(g)


@dataclass(frozen=True, kw_only=True)
class UnitData:
    """A unit's candidates (camera frame), their per-row columns (what --where sees) and the store."""

    store: object
    key: str
    grasps: GraspArray
    columns: dict[str, np.ndarray]
    gripper: object

    def graphs(self, rows: np.ndarray):
        """CSRGraphs of the given rows (one contiguous read, then the rows picked)."""
        from gtg_data.graphs.csr import CSRGraphs

        rows = np.asarray(rows, np.int64)
        if len(rows) == 0:
            return CSRGraphs.empty(self.store.meta.graph["k"])
        lo, hi = int(rows.min()), int(rows.max()) + 1
        g = self.store.read_graphs(self.key, lo, hi)
        return g.take(rows - lo)


def load_unit(store, unit) -> UnitData:
    """Read one committed unit: grasps plus label, graph and provenance columns, and part names."""
    from gtg_data.store.format.layout import PROVENANCE_COLUMNS

    spec = parse_unit(unit) if isinstance(unit, str) else unit
    u = store.unit(spec.key if hasattr(spec, "key") else spec)
    names = [n for n in store.column_names() if n not in ("scene", "frame", "camera")]
    raw = store.read_columns(u.key, names)
    grasps = GraspArray(np.asarray(raw.pop("grasp"), np.float32))
    gripper = store_gripper(store)
    part = np.asarray(raw["part"], np.int64)
    part_names = np.array(["", *gripper.part_names], dtype=object)
    cols = {"row": np.arange(len(grasps)), **raw,
            "part_name": part_names[np.clip(part + 1, 0, len(part_names) - 1)],
            "width": grasps.widths, "depth": grasps.depths, "height": grasps.heights}
    for k in PROVENANCE_COLUMNS:
        if k in cols:
            cols[k] = np.asarray(cols[k])
    return UnitData(store=store, key=u.key, grasps=grasps, columns=cols, gripper=gripper)


def select_rows(columns: dict[str, np.ndarray], n: int, *, where: str | None = None, top: int | None = None,
                sample: int | None = None, seed: int = 0) -> np.ndarray:
    """Row indices: --where filter, then --sample N drawn uniformly (seeded), then --top N by score.

    Returned in descending score order when top is given, otherwise ascending row order.
    """
    mask = np.ones(n, bool) if not where else evaluate_where(where, columns, length=n)
    rows = np.flatnonzero(mask)
    if sample is not None:
        if sample < 0:
            raise ValueError(f"--sample must be >= 0, got {sample}")
        if sample < len(rows):
            rows = np.sort(np.random.default_rng(seed).choice(rows, size=sample, replace=False))
    if top is not None:
        if top < 0:
            raise ValueError(f"--top must be >= 0, got {top}")
        score = np.asarray(columns["score"], np.float64)[rows]
        rows = rows[np.argsort(-score, kind="stable")[:top]]
    return rows


def grasp_colors(columns: dict, rows: np.ndarray, color_by: str) -> np.ndarray:
    from gtg_data.views import colors as cm

    if color_by == "class":
        return cm.class_colors(np.asarray(columns["cls"])[rows])
    if color_by == "score":
        return cm.score_colors(np.asarray(columns["score"])[rows])
    raise ValueError(f"--color must be 'class' or 'score', got {color_by!r}")


def _fmt(v) -> str:
    if isinstance(v, (float, np.floating)):
        return "inf" if np.isinf(v) else f"{float(v):.4f}"
    return str(v.item() if hasattr(v, "item") else v)


def grasp_metadata(columns: dict, rows: np.ndarray, *, extra: dict | None = None) -> list[dict]:
    """Entity metadata per selected row: candidate id, label, score, mu_min, object id, colliding part."""
    from gtg_data.label_classes import CLASS_NAMES

    out = []
    for r in rows:
        md = {"candidate_id": int(columns["row"][r]), "label": CLASS_NAMES.get(int(columns["cls"][r]), "?"),
              "cls": int(columns["cls"][r]), "score": _fmt(columns["score"][r]), "mu_min": _fmt(columns["mu_min"][r]),
              "object_id": int(columns["object_id"][r]), "part": columns["part_name"][r] or "none"}
        if "n_inside" in columns:
            md["n_inside"], md["num_nodes"] = int(columns["n_inside"][r]), int(columns["num_nodes"][r])
        md.update(extra or {})
        out.append({k: _fmt(v) for k, v in md.items()})
    return out


def view_unit(store_url, unit, out, *, where: str | None = None, top: int | None = None, sample: int | None = None,
              seed: int = 0, root=None, color_by: str = "class", graphs: bool = True, models: bool = True,
              max_triangles: int | None = None, max_graphs: int = MAX_GRAPHS) -> dict:
    """Write one unit of a store as a Foxglove MCAP; returns a summary (counts, frames, topics).

    root: GraspNet root for the RGB cloud and the object models (None: the store's recorded source root
    when it exists on this machine, else the cloud is the unit's graph nodes and no models are drawn).
    Graph entities are drawn for the first max_graphs selected grasps (up to 140 spheres each).
    """
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

    from gtg_data.sessions.writer import SessionWriter
    from gtg_data.store import open_store
    from gtg_data.views import scene as sc
    from gtg_data.views.entities import add_graph_entities, add_grasp_entities

    store = open_store(store_url) if not hasattr(store_url, "read_graphs") else store_url
    data = load_unit(store, unit)
    spec = parse_unit(data.key)
    rows = select_rows(data.columns, len(data.grasps), where=where, top=top, sample=sample, seed=seed)
    root_path = resolve_root(store, root)
    ctx = unit_context(data, spec, root_path, models=models, max_triangles=max_triangles)
    sel = GraspArray(data.grasps.array[rows])
    ns = 1_000_000_000
    gids = [f"grasp_{int(r):05d}" for r in rows]
    md = grasp_metadata(data.columns, rows, extra={"unit": data.key})
    upd = SceneUpdate()
    add_grasp_entities(upd, sel, gripper=data.gripper, rgba=grasp_colors(data.columns, rows, color_by), ids=gids, metadata=md, ns=ns,
                       frame_id=sc.CAMERA_FRAME)
    gupd = None
    if max_graphs < 0:
        raise ValueError(f"--max-graphs must be >= 0, got {max_graphs}")
    grows = rows[:max_graphs] if graphs else rows[:0]
    if graphs:
        gupd = SceneUpdate()
        add_graph_entities(gupd, data.graphs(grows), ids=[f"graph_{int(r):05d}" for r in grows], frame_ids=gids[:len(grows)],
                           metadata=md[:len(grows)], ns=ns)
    out = Path(out)
    with SessionWriter(out) as w:
        w.metadata("gtg.view", {
            "version": VIEW_VERSION, "kind": "unit", "store": str(store.url), "unit": data.key,
            "where": where or "", "top": top, "sample": sample, "seed": seed, "color_by": color_by,
            "gripper": data.gripper.name, "parts": list(data.gripper.part_names), "grasps": int(len(rows)),
            "candidates": int(len(data.grasps)), "graphs": int(len(grows)), "cloud": ctx.source,
            "root": str(root_path or ""),
        })
        sc.write_scene(w, ns, ctx, grasps=upd, graphs=gupd, grasp_frames=sc.grasp_transforms(sel, gids))
    return {"out": str(out), "unit": data.key, "grasps": int(len(rows)), "candidates": int(len(data.grasps)),
            "graphs": int(len(grows)),
            "cloud_points": int(len(ctx.points)), "cloud": ctx.source, "objects": len(ctx.meshes)}


def resolve_root(store, root):
    """The GraspNet root to use: the given one, else the store's recorded local root if it exists, else None."""
    if root is not None:
        from gtg_data.graspnet import GraspNetRoot

        GraspNetRoot(root)  # GraspNetFormatError naming the folder when it is no GraspNet root
        return Path(root)
    rec = str(store.meta.source.get("root", "") or "")
    if rec and "://" not in rec and (Path(rec) / "scenes").is_dir():
        return Path(rec)
    return None


def unit_context(data: UnitData, spec, root_path, *, models: bool = True, max_triangles: int | None = None):
    """SceneContext of a unit: from the GraspNet root when given, else its graph nodes in the camera frame."""
    from gtg_data.geometry import voxel_downsample_mean
    from gtg_data.views import scene as sc
    from gtg_data.views.boxes import to_camera

    if root_path is not None:
        from gtg_data.graspnet import GraspNetRoot

        root = GraspNetRoot(root_path)
        frame = root.scene(spec.scene).camera(spec.camera).frame(spec.frame)
        return sc.frame_context(frame, root, max_triangles=max_triangles or sc.MAX_MODEL_TRIANGLES, models=models)
    g = data.store.read_graphs(data.key)
    ptr = np.asarray(g.node_ptr, np.int64)
    owner = np.repeat(np.arange(len(ptr) - 1), np.diff(ptr))
    sub = GraspArray(data.grasps.array[owner]) if len(owner) else GraspArray(np.zeros((0, 17), np.float32))
    pts = to_camera(sub, np.asarray(g.node_xyz, np.float64)[:, None, :])[:, 0] if len(owner) else np.zeros((0, 3))
    if len(pts):
        pts = voxel_downsample_mean(pts.astype(np.float32), 0.003)
    return sc.SceneContext(points=np.asarray(pts, np.float32), rgb=None, source="graph nodes of the unit")
