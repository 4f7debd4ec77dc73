"""Mismatching grasps of a `gtg-data mismatch` run: pick K rows per confusion cell, rebuild their 6-DoF
grasps from the dense labels (mismatch.parquet keeps only the label indices), and draw them into an MCAP
(colour = confusion cell, the first colliding gripper part highlighted)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gtg_data.errors import GtgDataError
from gtg_data.formats import VIEW
from gtg_data.grasp import GraspArray
from gtg_data.views import colors as cm

TABLE_NAME = "mismatch.parquet"
SUMMARY_NAME = "summary.json"


@dataclass(frozen=True, kw_only=True)
class MismatchRun:
    """A mismatch output folder: the table as numpy columns, the summary, the gripper, the root."""

    folder: Path
    columns: dict[str, np.ndarray]
    summary: dict
    gripper: object
    root: Path

    @property
    def cells(self) -> np.ndarray:
        return cm.cell_names(self.columns["orig_valid"], self.columns["cls"])


def open_mismatch(folder, *, root=None) -> MismatchRun:
    """Read OUT/mismatch.parquet and OUT/summary.json; root defaults to the one the run recorded."""
    import pyarrow.parquet as pq

    from gtg_data.graspnet import GraspNetRoot
    from gtg_data.labels import load_gripper

    folder = Path(folder)
    table_path, summary_path = folder / TABLE_NAME, folder / SUMMARY_NAME
    for p in (table_path, summary_path):
        if not p.is_file():
            raise GtgDataError(f"{p}: not found (is {folder} the --out folder of `gtg-data mismatch`?)")
    summary = json.loads(summary_path.read_text())
    t = pq.read_table(table_path)
    cols = {name: t.column(name).to_numpy(zero_copy_only=False) for name in t.column_names}
    g = summary.get("gripper", {})
    name, source = g.get("name", "full_body"), g.get("source", "")
    from gtg_data.labels.gripper import BUILTIN

    gripper = load_gripper(name if name in BUILTIN else source)
    root = Path(root if root is not None else summary.get("root", ""))
    GraspNetRoot(root)  # GraspNetFormatError naming the folder when it is not a GraspNet root
    return MismatchRun(folder=folder, columns=cols, summary=summary, gripper=gripper, root=root)


def pick_per_cell(cells: np.ndarray, *, per_cell: int, seed: int = 0, wanted=cm.MISMATCH_CELL_NAMES) -> dict[str, np.ndarray]:
    """Up to per_cell row indices of each wanted confusion cell, drawn uniformly (seeded), sorted."""
    if per_cell < 0:
        raise ValueError(f"--per-cell must be >= 0, got {per_cell}")
    rng = np.random.default_rng(seed)
    out = {}
    for name in wanted:
        rows = np.flatnonzero(cells == name)
        if len(rows) > per_cell:
            rows = np.sort(rng.choice(rows, size=per_cell, replace=False))
        out[name] = rows
    return out


def expand_rows(run: MismatchRun, rows: np.ndarray) -> GraspArray:
    """The camera-frame 6-DoF grasps of table rows: dense label entries re-expanded, posed per frame."""
    from gtg_data.analysis.expand import expand_entries
    from gtg_data.graspnet import GraspNetRoot

    c = run.columns
    rows = np.asarray(rows, np.int64)
    out = np.zeros((len(rows), 17), np.float32)
    root = GraspNetRoot(run.root)
    key = np.stack([c["scene"][rows].astype(np.int64), c["object_id"][rows].astype(np.int64)], axis=1)
    for scene_id, oid in np.unique(key, axis=0) if len(rows) else []:  # one label read per (scene, object)
        sel = np.flatnonzero((key[:, 0] == scene_id) & (key[:, 1] == oid))
        r = rows[sel]
        label = root.grasp_label(int(oid))
        entries = tuple(np.asarray(c[k][r], np.int64) for k in ("point", "view", "angle", "depth"))
        obj = expand_entries(label.points, label.offsets, label.scores, object_id=int(oid), entries=entries)
        cam = root.scene(int(scene_id))
        for (camera, fid) in {(str(c["camera"][i]), int(c["frame"][i])) for i in r}:
            pose = cam.camera(camera).frame(fid).object_poses[int(oid)]
            m = np.array([str(c["camera"][i]) == camera and int(c["frame"][i]) == fid for i in r])
            out[sel[m]] = obj.transformed(pose).array[m]
    return GraspArray(out)


def row_metadata(run: MismatchRun, rows: np.ndarray, cells: np.ndarray) -> list[dict]:
    c = run.columns
    keys = ("scene", "camera", "frame", "object_id", "point", "view", "angle", "depth", "orig_mu", "orig_score",
            "orig_valid", "orig_collision", "cls", "score", "mu_min", "collision", "empty", "part")
    out = []
    for r in rows:
        md = {"row": int(r), "cell": cells[r]}
        for k in keys:
            v = c[k][r]
            v = v.item() if hasattr(v, "item") else v
            md[k] = (f"{v:.4f}" if np.isfinite(v) else str(v)) if isinstance(v, float) else str(v)
        md["part"] = md["part"] or "none"
        out.append(md)
    return out


def write_mismatch_mcap(folder, mcap_path, *, root=None, per_cell: int = 20, seed: int = 0,
                        cells=cm.MISMATCHING_CELLS, models: bool = True) -> dict:
    """Draw up to per_cell grasps of each confusion cell into an MCAP, one scene (unit) per second of log time.

    Every unit replaces the previous one (SceneUpdate deletions), so Foxglove's timeline steps through them.
    """
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

    from gtg_data.graspnet import GraspNetRoot
    from gtg_data.sessions.writer import SessionWriter
    from gtg_data.views import scene as sc
    from gtg_data.views.entities import add_grasp_entities

    run = open_mismatch(folder, root=root)
    cell_of = run.cells
    picked = pick_per_cell(cell_of, per_cell=per_cell, seed=seed, wanted=cells)
    rows = np.sort(np.concatenate([v for v in picked.values()] or [np.zeros(0, np.int64)])).astype(np.int64)
    grasps = expand_rows(run, rows)
    c = run.columns
    units = sorted({(int(c["scene"][r]), str(c["camera"][r]), int(c["frame"][r])) for r in rows})
    gn = GraspNetRoot(run.root)
    md_all = row_metadata(run, rows, cell_of)
    colors = np.array([cm.cell_color(cell_of[r]) for r in rows]).reshape(-1, 4)
    mcap_path = Path(mcap_path)
    with SessionWriter(mcap_path) as w:
        w.metadata("gtg.view", {
            "version": VIEW.version, "kind": "mismatch", "folder": str(run.folder), "root": str(run.root),
            "gripper": run.gripper.name, "parts": list(run.gripper.part_names), "per_cell": per_cell,
            "seed": seed, "cells": list(cells), "grasps": int(len(rows)),
            "cell_counts": {k: int(len(v)) for k, v in picked.items()},
            "units": [f"{s}/{cam}/{f}" for s, cam, f in units],
            "colors": {name: list(col) for name, col in cm.MISMATCH_CELLS.values()},
        })
        for i, (s, cam, f) in enumerate(units):
            ns = (i + 1) * 1_000_000_000
            m = np.array([(int(c["scene"][r]), str(c["camera"][r]), int(c["frame"][r])) == (s, cam, f) for r in rows])
            sub = GraspArray(grasps.array[m])
            ids = [f"grasp_{int(r):06d}" for r in rows[m]]
            upd = SceneUpdate()
            add_grasp_entities(upd, sub, gripper=run.gripper, rgba=colors[m], ids=ids, metadata=[md_all[j] for j in np.flatnonzero(m)], ns=ns,
                               frame_id=sc.CAMERA_FRAME, highlight_part=c["part_index"][rows[m]])
            ctx = sc.frame_context(gn.scene(s).camera(cam).frame(f), gn, models=models)
            sc.write_scene(w, ns, ctx, grasps=upd, graphs=None, grasp_frames=sc.grasp_transforms(sub, ids), replace=i > 0)
    return {"out": str(mcap_path), "grasps": int(len(rows)), "units": len(units),
            "cells": {k: int(len(v)) for k, v in picked.items()}}
