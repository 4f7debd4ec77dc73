"""Run the label-mismatch analysis over scenes x cameras x frames with dask; write table, summary, figures."""

from __future__ import annotations

import json
import logging
import time
from pathlib import Path

from gtg_data.analysis.config import MismatchConfig
from gtg_data.analysis.figures import plot_label_histogram, plot_mismatch
from gtg_data.analysis.stats import MismatchStats
from gtg_data.analysis.table import merge_parts, part_path, remove_parts
from gtg_data.analysis.unit import MismatchTask, run_unit
from gtg_data.config import to_dict
from gtg_data.progress import progress

log = logging.getLogger(__name__)

TABLE_NAME = "mismatch.parquet"
SUMMARY_NAME = "summary.json"
FIGURE_MISMATCH = "mismatch.png"
FIGURE_LABELS = "label_histogram.png"


def plan_tasks(
    root: str | Path,
    scenes, cameras, frames, gripper, parts_dir: Path, config: MismatchConfig, label_config=None,
) -> list[MismatchTask]:
    """Tasks in canonical order (scene, camera, frame); frames chunked by config.frames_per_unit.

    `gripper`: the loaded labels.Gripper every task relabels with (read once, here in the driver).

    Checks up front that every scene, camera and frame exists (GraspNetFormatError / ValueError naming it).
    """
    from gtg_data.graspnet import GraspNetRoot

    gn = GraspNetRoot(root)
    tasks = []
    for s in sorted({int(x) for x in scenes}):
        scene = gn.scene(s)
        for cam_name in cameras:
            cam = scene.camera(cam_name)
            available = set(int(f) for f in cam.frame_ids)
            wanted = sorted({int(f) for f in frames})
            missing = [f for f in wanted if f not in available]
            if missing:
                raise ValueError(f"scene {s} camera {cam_name}: frame(s) {missing} not on disk "
                                 f"(has {len(available)} frames)")
            step = config.frames_per_unit
            for i in range(0, len(wanted), step):
                tasks.append(MismatchTask(str(root), s, cam_name, tuple(wanted[i:i + step]), gripper,
                                          str(parts_dir), config, label_config))
    return tasks


def _execute(tasks: list[MismatchTask], workers: int | None, scheduler: str | None) -> MismatchStats:
    """Run the tasks (in this process when workers is None and no scheduler, else on dask); merged counts."""
    from gtg_data.cluster import scheduler_address

    total = MismatchStats(config=tasks[0].config) if tasks else MismatchStats()
    if workers is None and scheduler_address(scheduler) is None:
        for task in progress(tasks, total=len(tasks), desc="mismatch", unit="unit"):  # no dask
            total.merge(run_unit(task))
        return total
    from distributed import as_completed

    from gtg_data.cluster import dask_client

    with dask_client(workers=workers or 0, scheduler=scheduler) as client:
        # gtg-data errors pickle, so a worker's GraspNetFormatError / SchemaError is raised here by .result()
        futures = client.map(run_unit, tasks, key=[t.key for t in tasks], pure=False)
        try:
            bar = progress(total=len(futures), desc="mismatch", unit="unit")
            for fut in as_completed(futures):
                stats = fut.result()
                fut.release()
                total.merge(stats)
                bar.update(1)
            bar.close()
        except BaseException:
            client.cancel(futures)
            raise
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
    OUT/mismatch.png and OUT/label_histogram.png. Tasks run on a dask LocalCluster of `workers`
    processes (0 = one per CPU core), or on `scheduler` / $DASK_SCHEDULER_ADDRESS; workers=None with no
    scheduler runs them one after another in this process, without dask.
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
    tasks = plan_tasks(root, scenes, cameras, frames, grip, parts_dir, config, label_config)
    if not tasks:
        raise ValueError("nothing to analyse: no scenes, cameras or frames given")
    stats = _execute(tasks, workers, scheduler)
    wall = time.perf_counter() - t0
    parts = [part_path(parts_dir, t.scene, t.camera, list(t.frames)) for t in tasks]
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
    (out / SUMMARY_NAME).write_text(json.dumps(summary, indent=2) + "\n")
    plot_mismatch(stats, out / FIGURE_MISMATCH, title=f"GraspNet labels vs {grip.name}")
    plot_label_histogram(stats, out / FIGURE_LABELS)
    log.info("mismatch: %d grasps from %d unit(s) in %.1fs -> %s", stats.rows, len(tasks), wall, out)
    return summary
