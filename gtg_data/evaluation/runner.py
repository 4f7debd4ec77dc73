"""evaluate_dump: the GraspNet protocol over many frames of a dump folder (gtg_data.fanout), with scene/split AP."""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gtg_data.config import to_dict
from gtg_data.evaluation.ap import ap_summary
from gtg_data.evaluation.dump import dump_path, read_dump_file
from gtg_data.evaluation.protocol import EvalConfig, evaluate_frame
from gtg_data.formats import EVAL_RESULT

log = logging.getLogger(__name__)
RESULT_FORMAT = EVAL_RESULT.tag  # "gtg-data-eval/1" (gtg_data/formats.py)

_WORKER: dict = {}  # per process: root path -> (GraspNetRoot, model cache)


@dataclass(frozen=True, kw_only=True)
class FrameTask:
    dump: str
    root: str
    camera: str
    scene_id: int
    frame_id: int
    on_invalid: str
    config: EvalConfig


def _root(path: str):
    from gtg_data.graspnet import GraspNetRoot

    if path not in _WORKER:
        _WORKER[path] = (GraspNetRoot(path), {})
    return _WORKER[path]


def run_task(task: FrameTask) -> dict:
    """Evaluate one (scene, frame) of a dump; returns the JSON-ready per-frame record."""
    from gtg_data.labels.scene import SceneModel

    root, cache = _root(task.root)
    frame = root.scene(task.scene_id).camera(task.camera).frame(task.frame_id)
    path = dump_path(task.dump, scene_id=task.scene_id, camera=task.camera, frame_id=task.frame_id)
    grasps, warnings = read_dump_file(path, frame.object_ids, on_invalid=task.on_invalid,
                                     max_grasps=task.config.max_grasps)
    for w in warnings:
        log.warning(w)
    scene = SceneModel.from_frame(frame, root, voxel_size=task.config.voxel_size,
                                  cache=cache.setdefault(task.scene_id, {}))
    res = evaluate_frame(grasps, scene, task.config, name=str(path))
    res.warnings[:0] = warnings
    return {"scene": task.scene_id, "frame": task.frame_id, **res.to_dict()}


def format_results(res: dict) -> str:
    """The AP table of evaluate_dump's result: one row per scene, then the splits and the overall figures."""
    lines = [f"{'scene':>8} {'frames':>6} {'AP':>8} {'AP0.8':>8} {'AP0.4':>8}"]
    for sid, s in res["scenes"].items():
        lines.append(f"{sid:>8} {s['num_frames']:>6} {100 * s['ap']:8.2f} {100 * s['ap_0.8']:8.2f} "
                     f"{100 * s['ap_0.4']:8.2f}")
    for name, s in res["splits"].items():
        lines.append(f"{name:>12} ({s['num_scenes']} scenes) AP {100 * s['ap']:.2f}  AP0.8 {100 * s['ap_0.8']:.2f}  "
                     f"AP0.4 {100 * s['ap_0.4']:.2f}")
    o = res["overall"]
    lines.append(f"overall ({len(res['frames'])} frames): AP {100 * o['ap']:.2f}  AP0.8 {100 * o['ap_0.8']:.2f}  "
                 f"AP0.4 {100 * o['ap_0.4']:.2f}")
    return "\n".join(lines)


def summarise(frames: list[dict], config: EvalConfig) -> dict:
    """Scene, split and overall AP from per-frame records (plain means of the precision matrices)."""
    from gtg_data.graspnet import SPLITS

    mats: dict[int, list[np.ndarray]] = {}
    for f in frames:
        mats.setdefault(f["scene"], []).append(np.asarray(f["precision"]))
    scenes = {}
    scene_mat = {}
    for sid in sorted(mats):
        m = np.stack(mats[sid])
        scene_mat[sid] = m.mean(axis=0)
        scenes[str(sid)] = {**ap_summary(m, config.mu_list, config.ap_mu), "num_frames": len(m)}
    splits = {}
    for name, ids in SPLITS.items():
        have = [sid for sid in ids if sid in scene_mat]
        if have:
            m = np.stack([scene_mat[s] for s in have])
            splits[name] = {**ap_summary(m, config.mu_list, config.ap_mu), "num_scenes": len(have)}
    overall = ap_summary(np.stack([np.asarray(f["precision"]) for f in frames]), config.mu_list,
                         config.ap_mu) if frames else {}
    return {"scenes": scenes, "splits": splits, "overall": overall}


def evaluate_dump(
    dump: str | Path,
    root: str | Path,
    *,
    camera: str,
    scenes: list[int],
    frames: list[int] | None = None,
    workers: int = 1,
    scheduler: str | None = None,
    config: EvalConfig = EvalConfig(),
    on_invalid: str = "error",
) -> dict:
    """Evaluate DUMP/scene_XXXX/<camera>/NNNN.npy for the given scenes (all frames on disk unless given).

    The frames come from gtg_data.unit_plan (a frame not on disk is an error naming it) and each must have
    its dump file (DumpFormatError) before any is evaluated. They run through gtg_data.fanout.run_units: in
    this process for workers=1 (and no scheduler), else a dask LocalCluster of `workers` processes or
    `scheduler` / $DASK_SCHEDULER_ADDRESS. Failure policy "raise": the first failing frame stops the
    evaluation (the frames left are cancelled), as an AP over some of the frames would read as the whole.
    Returns {"format", "camera", "config", "mu_list", "frames": [...], "scenes", "splits", "overall"}.
    """
    from gtg_data.errors import DumpFormatError
    from gtg_data.fanout import run_units
    from gtg_data.graspnet import CAMERAS
    from gtg_data.unit_plan import plan_units

    if camera not in CAMERAS:
        raise ValueError(f"unknown camera {camera!r}; expected one of {CAMERAS}")
    if not Path(dump).is_dir():
        raise ValueError(f"dump folder {dump} does not exist")
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    plan = plan_units(root, scenes=scenes, cameras=[camera], frames=frames, missing="error")
    tasks = []
    for u in plan.units:
        p = dump_path(dump, scene_id=u.scene, camera=camera, frame_id=u.frame)
        if not p.is_file():
            raise DumpFormatError(p, f"missing prediction file for scene {u.scene}, {camera}, frame {u.frame}")
        tasks.append(FrameTask(dump=str(dump), root=str(root), camera=camera, scene_id=u.scene, frame_id=u.frame,
                               on_invalid=on_invalid, config=config))
    outcomes = run_units(run_task, tasks, workers=None if workers == 1 else workers, scheduler=scheduler,
                         on_error="raise", desc="evaluate", unit="frame")
    records = [o.result for o in outcomes]  # in task order: sorted by scene, frame
    return {
        "format": RESULT_FORMAT,
        "dump": str(dump),
        "root": str(root),
        "camera": camera,
        "config": to_dict(config),
        "mu_list": list(config.mu_list),
        "frames": records,
        **summarise(records, config),
    }
