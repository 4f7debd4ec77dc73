"""Run the label-mismatch analysis over scenes x cameras x frames (gtg_data.fanout); write table, summary,
figures."""

from __future__ import annotations

import logging
import time
from pathlib import Path

from gtg_data.analysis.config import MismatchConfig
from gtg_data.analysis.figures import plot_label_histogram, plot_mismatch
from gtg_data.analysis.stats import MismatchStats
from gtg_data.analysis.table import merge_parts, part_path, remove_parts
from gtg_data.analysis.unit import MismatchTask, run_unit
from gtg_data.config import to_dict
from gtg_data.fanout import run_units
from gtg_data.files import write_json
from gtg_data.unit_plan import plan_units

log = logging.getLogger(__name__)

TABLE_NAME = "mismatch.parquet"
SUMMARY_NAME = "summary.json"
FIGURE_MISMATCH = "mismatch.png"
FIGURE_LABELS = "label_histogram.png"


def plan_tasks(root: str | Path, scenes, *, cameras, frames, gripper, parts_dir: Path, config: MismatchConfig,
               label_config=None) -> list[MismatchTask]:
    """Tasks in canonical order (scene, camera, frame); frames chunked by config.frames_per_unit.

    `gripper`: the loaded labels.Gripper every task relabels with (read once, here in the driver).
    The units come from gtg_data.unit_plan: every scene, camera and frame must exist (GraspNetFormatError /
    ValueError naming it) before any task starts.
    """
    plan = plan_units(root, scenes=scenes, cameras=cameras, frames=frames, missing="error")
    by_camera: dict[tuple[int, str], list[int]] = {}
    for u in plan.units:
        by_camera.setdefault((u.scene, u.camera), []).append(u.frame)
    tasks = []
    step = config.frames_per_unit
    for (s, cam_name), ids in by_camera.items():
        for i in range(0, len(ids), step):
            tasks.append(MismatchTask(root=str(root), scene=s, camera=cam_name, frames=tuple(ids[i:i + step]),
                                      gripper=gripper, parts_dir=str(parts_dir), config=config,
                                      label_config=label_config))
    return tasks


def _execute(tasks: list[MismatchTask], *, workers: int | None, scheduler: str | None) -> MismatchStats:
    """Run the tasks through gtg_data.fanout.run_units; the merged counts.

    Failure policy "raise": the first failing task stops the analysis (its error, e.g. a GraspNetFormatError
    naming a file, propagates; the tasks left are cancelled): counts over a subset of the frames asked for
    would be reported as if they were the whole."""
    total = MismatchStats(config=tasks[0].config) if tasks else MismatchStats()
    run_units(run_unit, tasks, workers=workers, scheduler=scheduler, on_error="raise", desc="mismatch",
              unit="unit", on_done=lambda o: total.merge(o.result))
    return total


def run_mismatch(
    root: str | Path,
    scenes,
    out: str | Path,
    *,
    cameras=("kinect",),
    frames=(0,),
    gripper: str = "full_body",
    config: MismatchConfig | None = None,
    label_config=None,
    workers: int | None = 0,
    scheduler: str | None = None,
) -> dict:
    """Compare GraspNet's dense labels with labels recomputed by `gripper`; returns the summary dict.

    Writes OUT/mismatch.parquet (one row per grasp and frame), OUT/summary.json and the figures
    OUT/mismatch.png and OUT/label_histogram.png. Tasks run through gtg_data.fanout.run_units: a dask
    LocalCluster of `workers` processes (0 = one per CPU core), or `scheduler` / $DASK_SCHEDULER_ADDRESS, or
    "inline" (workers=None with no scheduler) one after another in this process. The first failing task
    stops the analysis (the others are cancelled) and its error propagates.
    """
    import dataclasses

    from gtg_data.labels import LabelConfig, load_gripper

    config = config or MismatchConfig()
    # `gripper` is the gripper of this comparison; the recorded label config names it
    label_config = dataclasses.replace(label_config if label_config is not None else LabelConfig(), gripper=str(gripper))
    grip = load_gripper(label_config.gripper)  # once, here: SchemaError naming the file before any worker starts
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    parts_dir = out / "parts"
    remove_parts(parts_dir)
    t0 = time.perf_counter()
    tasks = plan_tasks(root, scenes, cameras=cameras, frames=frames, gripper=grip, parts_dir=parts_dir, config=config,
                       label_config=label_config)
    if not tasks:
        raise ValueError("nothing to analyse: no scenes, cameras or frames given")
    stats = _execute(tasks, workers=workers, scheduler=scheduler)
    wall = time.perf_counter() - t0
    parts = [part_path(parts_dir, scene=t.scene, camera=t.camera, frames=list(t.frames)) for t in tasks]
    meta = {"gripper": grip.name, "gripper_source": grip.source, "config": to_dict(config)}
    rows = merge_parts([p for p in parts if p.exists()], out / TABLE_NAME, meta)
    remove_parts(parts_dir)
    summary = {
        "root": str(root),
        "scenes": sorted({t.scene for t in tasks}),
        "cameras": list(cameras),
        "frames": sorted({f for t in tasks for f in t.frames}),
        "gripper": {"name": grip.name, "source": grip.source, "parts": list(grip.part_names)},
        "config": to_dict(config),
        "label_config": to_dict(label_config),
        "wall_seconds": wall,
        "grasps_per_second": stats.rows / wall if wall > 0 else None,
        "table": TABLE_NAME,
        "table_rows": rows,
        **stats.summary(),
    }
    write_json(out / SUMMARY_NAME, summary, indent=2)
    plot_mismatch(stats, out / FIGURE_MISMATCH, title=f"GraspNet labels vs {grip.name}")
    plot_label_histogram(stats, out / FIGURE_LABELS)
    log.info("mismatch: %d grasps from %d unit(s) in %.1fs -> %s", stats.rows, len(tasks), wall, out)
    return summary
