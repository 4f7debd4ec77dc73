"""`gtg-data simulate`: physics trials of labelled grasps over many units (gtg_data.fanout); table, summary, figure."""

from __future__ import annotations

import json
import logging
import shutil
import time
from pathlib import Path

import numpy as np

from gtg_data.config import to_dict
from gtg_data.errors import StoreError
from gtg_data.fanout import resolve_scheduler
from gtg_data.files import write_json
from gtg_data.formats import SIM_SUMMARY
from gtg_data.progress import progress
from gtg_data.sim.config import SimConfig
from gtg_data.sim.unit import SimTask, run_unit
from gtg_data.store.format.layout import UnitSpec
from gtg_data.unit_plan import plan_units as plan_frames

log = logging.getLogger(__name__)

TABLE_NAME = "sim.parquet"
SUMMARY_NAME = "summary.json"
FIGURE_NAME = "calibration.png"


def plan_units(store: str | None, root: str | None, *, units=None, scenes=None, cameras=("kinect",),
               frames=(0,)) -> tuple[str, list[UnitSpec]]:
    """(root, units to simulate): a store's committed units with graphs (optionally only the `units` keys), or
    the scene x camera x frame units of a root (gtg_data.unit_plan: a frame not on disk is an error). The
    root of a store defaults to its recorded source root."""
    from gtg_data.graspnet import GraspNetRoot

    if store:
        from gtg_data.store import open_store

        s = open_store(store)
        root = root or s.meta.source.get("root") or ""
        if not root:
            raise StoreError(f"{store}: the store records no source root; pass --root")
        todo = [UnitSpec(u.scene, u.camera, u.frame) for u in s.units if u.num_graphs > 0]
        if units:
            wanted = {UnitSpec.parse(k).key for k in units}
            have = {u.key for u in s.units}
            missing = sorted(wanted - have)
            if missing:
                raise StoreError(f"{store}: unit(s) {missing} are not committed")
            todo = [UnitSpec(u.scene, u.camera, u.frame) for u in s.units if u.key in wanted]
        GraspNetRoot(root)  # GraspNetFormatError early when the root is gone
        return str(root), todo
    if not root:
        raise ValueError("give --store STORE or --root ROOT")
    gn = GraspNetRoot(root)
    if units:
        return str(root), sorted({UnitSpec.parse(k) for k in units})
    return str(root), list(plan_frames(gn, scenes=scenes, cameras=cameras, frames=frames, missing="error").units)


class _TrialProgress:
    """One bar over the trials of every unit (total known as units plan theirs); units done in its postfix.
    Off a terminal a line on stderr at most every PROGRESS_LINE_S seconds, and always for the first and last."""

    def __init__(self, units: int):
        self.bar = progress(desc="simulate", unit="trial", lines=True, min_interval=PROGRESS_LINE_S)
        self.units, self.done_units, self.planned = units, 0, {}

    def event(self, e: dict) -> None:
        if "planned" in e:
            self.planned[e["unit"]] = int(e["planned"])
            self.bar.total = sum(self.planned.values())
            self.bar.set_postfix(units=f"{self.done_units}/{self.units}", started=e["unit"])
            self.bar.refresh()
        if e.get("trials"):
            self.bar.set_postfix(units=f"{self.done_units}/{self.units}")
            self.bar.update(int(e["trials"]))

    def unit_done(self, report: dict) -> None:
        self.done_units += 1
        self.bar.set_postfix(units=f"{self.done_units}/{self.units}", last=report["unit"])
        self.bar.refresh()

    def close(self) -> None:
        self.bar.close()


PROGRESS_LINE_S = 10.0  # seconds between progress lines off a terminal


def _execute(tasks: list[SimTask], *, workers: int | None, scheduler: str | None) -> list[dict]:
    """Run the units through gtg_data.fanout.run_units with a progress bar over their trials (the units
    report each trial, from dask workers through a distributed Queue, so a long unit is not silent).

    Failure policy "raise": the first failing unit stops the run (a table missing units would give rates
    that silently leave them out), and the units not finished are cancelled."""
    from gtg_data.fanout import run_units

    bar = _TrialProgress(len(tasks))
    try:
        outcomes = run_units(run_unit, tasks, workers=workers, scheduler=scheduler, on_error="raise",
                             progress=False, on_done=lambda o: bar.unit_done(o.result), events=bar.event)
    finally:
        bar.close()
    return [o.result for o in outcomes]


def throughput(reports: list[dict], trials: int, wall: float) -> dict:
    """Throughput figures of a run from its unit reports (each unit runs whole on one worker).

    trials_per_second: trials / the run's wall time; trials_per_second_per_worker: trials / the summed wall
    time of the units (what one worker process does per second, set-up included: reading the frame,
    generating and labelling candidates, convex decomposition of the objects, building the world);
    physics_trials_per_second: trials / the seconds spent inside the trials alone.
    """
    unit_s = float(sum(r["wall_s"] for r in reports))
    trial_s = float(sum(r["trial_wall_s"] for r in reports))
    return {"wall_seconds": wall, "unit_seconds": unit_s, "trial_seconds": trial_s,
            "setup_seconds": max(0.0, unit_s - trial_s),
            "trials_per_second": trials / wall if wall > 0 else None,
            "trials_per_second_per_worker": trials / unit_s if unit_s > 0 else None,
            "physics_trials_per_second": trials / trial_s if trial_s > 0 else None}


def read_table(path: str | Path) -> dict[str, np.ndarray]:
    import pyarrow.parquet as pq

    t = pq.read_table(path)
    return {name: t.column(name).to_numpy(zero_copy_only=False) for name in t.column_names}


def run_simulate(out: str | Path, *, store: str | None = None, root: str | None = None, units=None, scenes=None,
                 cameras=("kinect",), frames=(0,), sample: int = 20, config: SimConfig | None = None,
                 score_edges=(0.0, 0.25, 0.5, 0.75, 1.0), seed: int = 0, workers: int | None = 0,
                 scheduler: str | None = None, pipeline=None) -> dict:
    """Simulate `sample` grasps per label class of every unit at every friction of `config`.

    Writes OUT/sim.parquet (one row per trial = grasp x friction), OUT/summary.json and OUT/calibration.png.
    The units run through gtg_data.fanout.run_units: a dask LocalCluster of `workers` processes (0 = CPU
    cores), or `scheduler` / $DASK_SCHEDULER_ADDRESS, or "inline" (workers=None with no scheduler) in this
    process. The first failing unit stops the run (the others are cancelled) and its error propagates.
    """
    import pyarrow.parquet as pq

    config = config or SimConfig()
    if sample < 0:
        raise ValueError(f"--sample must be >= 0, got {sample}")
    edges = tuple(float(e) for e in score_edges)
    if len(edges) < 2 or any(b <= a for a, b in zip(edges[:-1], edges[1:])):
        raise ValueError(f"score bin edges must increase, got {edges}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    parts = out / "parts"
    shutil.rmtree(parts, ignore_errors=True)
    t0 = time.perf_counter()
    root, todo = plan_units(store, root, units=units, scenes=scenes, cameras=cameras, frames=frames)
    if not todo:
        raise ValueError("nothing to simulate: no units")
    where = {"inline": "in this process", "threads": "on threads"}.get(resolve_scheduler(scheduler, workers),
                                                                        "on dask")
    log.info("simulate: %d unit(s) %s, %s grasps per label class each, %d friction(s)%s", len(todo), where,
             sample or "all", len(config.frictions),
             "; a unit's first trials wait for the CoACD decomposition of its objects (minutes for some shapes, "
             "cached after the first time)" if config.decomp.method == "coacd" else "")
    tasks = [SimTask(root=root, scene=u.scene, camera=u.camera, frame=u.frame, parts_dir=str(parts), config=config,
                     sample=sample, score_edges=edges, seed=seed, store=store, pipeline=pipeline) for u in todo]
    reports = _execute(tasks, workers=workers, scheduler=scheduler)
    wall = time.perf_counter() - t0
    files = sorted(p for p in parts.glob("*.parquet"))
    import pyarrow as pa

    table = pa.concat_tables([pq.read_table(p) for p in files]) if files else None
    if table is None or table.num_rows == 0:
        raise ValueError("no trials were run (no grasps in the sampled units)")
    table = table.replace_schema_metadata({"gtg.sim_config": json.dumps(to_dict(config))})
    pq.write_table(table, out / TABLE_NAME)
    shutil.rmtree(parts, ignore_errors=True)
    from gtg_data.sim.stats import summarize

    cols = read_table(out / TABLE_NAME)
    summary = {
        "format": SIM_SUMMARY.tag,  # "gtg-data-sim/1"
        "source": {"store": store, "root": root},
        "units": [r["unit"] for r in sorted(reports, key=lambda r: r["unit"])],
        "sample_per_class": sample,
        "seed": seed,
        "score_bin_edges": list(edges),
        "frictions": list(config.frictions),
        "config": to_dict(config),
        "grasps": int(sum(r["grasps"] for r in reports)),
        "trials": int(table.num_rows),
        **throughput(reports, int(table.num_rows), wall),
        "table": TABLE_NAME,
        "by_friction": summarize(cols, config.frictions, edges),
    }
    write_json(out / SUMMARY_NAME, summary, indent=2)
    from gtg_data.sim.figures import plot_calibration

    plot_calibration(summary, out / FIGURE_NAME, edges=edges)
    log.info("simulate: %d trials over %d unit(s) in %.1fs -> %s", table.num_rows, len(tasks), wall, out)
    return summary


def format_summary(summary: dict) -> str:
    """Success rate per class and feasible bin at each friction, as a text table with a legend of its columns."""
    from gtg_data.sim.stats import bin_labels

    heads = ["-1", "-0.5", *bin_labels(summary["score_bin_edges"])]
    lines = ["lifted / trials (success rate) per label class and feasible score bin, one row per friction:",
             "friction  " + "  ".join(f"{h:>14}" for h in heads) + "  FC agreement"]
    for mu, s in summary["by_friction"].items():
        cells = [*s["by_class"].values()][:2] + list(s["by_score_bin"].values())
        txt = [f"{c['successes']}/{c['n']}" + (f" {100 * c['rate']:.0f}%" if c["rate"] is not None else "") for c in cells]
        agree = s["force_closure_agreement"]["agreement"]
        lines.append(f"{mu:>8}  " + "  ".join(f"{t:>14}" for t in txt)
                     + (f"  {100 * agree:11.0f}%" if agree is not None else f"  {'-':>12}"))
    lines += [
        "columns: -1 = grasps labelled collision or empty; -0.5 = collision-free but no force closure up to the",
        "  labels' largest friction; [a, b) = feasible grasps whose label score lies in [a, b) (higher: force",
        "  closure at a lower friction); FC agreement = share of trials whose outcome (lifted or not) matches the",
        "  analytic verdict at that friction (force closure: collision-free, not empty, mu_min <= friction).",
    ]
    return "\n".join(lines)


def format_throughput(summary: dict) -> str:
    """One line: trials, time, and trials per second over the run and per worker (set-up included)."""
    parts = [f"{summary['trials']} trials of {summary['grasps']} grasps in {summary['wall_seconds']:.1f} s"]
    rate, per, phys = (summary.get(k) for k in ("trials_per_second", "trials_per_second_per_worker",
                                                "physics_trials_per_second"))
    if rate:
        parts.append(f"{rate:.2f} trials/s")
    if per:
        setup = summary.get("setup_seconds", 0.0)
        parts.append(f"{per:.2f} trials/s per worker ({summary['unit_seconds']:.1f} s of worker time, "
                     f"{setup:.1f} s of it set-up: frame, candidates and labels, convex decomposition)")
    if phys:
        parts.append(f"{phys:.1f} trials/s in the physics alone")
    return "; ".join(parts)
