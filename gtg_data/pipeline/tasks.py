"""The two task functions the workers run: build one unit, or relabel one stored unit.

A task is self-contained (it opens the GraspNet root and the store itself), writes only its own
unit group, and returns a small UnitReport; exceptions propagate so the runner (gtg_data.fanout) can retry
the task and record the failure.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from time import perf_counter

import numpy as np

from gtg_data.errors import GtgDataError
from gtg_data.grasp import GraspArray
from gtg_data.pipeline import sink
from gtg_data.pipeline.stages import StageFunctions
from gtg_data.pipeline.units import Unit, unit_seed


@dataclass(frozen=True, kw_only=True)
class UnitJob:
    """Everything a task needs besides its unit (one object shared by all tasks of a run)."""

    cfg: object  # PipelineConfig (typed loosely to keep this module import-light on the workers)
    root: str
    store: str
    candidate_config_hash: str
    label_config_hash: str
    run_id: str | None = None  # the driver's store-lock run id; a task refuses to write if another run holds the lock
    gripper: object = None  # cfg.label.gripper loaded once by the driver (a labels.Gripper); label_config_hash is its digest
    stages: StageFunctions = field(default_factory=StageFunctions)


@dataclass(frozen=True, kw_only=True)
class UnitReport:
    """What a finished task reports back (small: counts and timings, never arrays)."""

    key: str
    scene: int
    camera: str
    frame: int
    action: str  # "built" | "relabelled"
    num_graphs: int
    class_counts: tuple[int, int, int]  # graphs per class (collision, low quality, feasible)
    seconds: dict[str, float]  # wall time per stage on the worker


def _class_counts(cls) -> tuple[int, int, int]:
    counts = np.bincount(np.asarray(cls, dtype=np.int64).clip(0, 2), minlength=3)
    return int(counts[0]), int(counts[1]), int(counts[2])


def _check_lengths(unit: Unit, n: int, **lengths: int) -> None:
    bad = {k: v for k, v in lengths.items() if v != n}
    if bad:
        raise GtgDataError(f"unit {unit.key}: stage outputs disagree: {n} candidates but {bad}")


def build_unit(unit: Unit, job: UnitJob) -> UnitReport:
    """load -> candidates -> labels -> graphs -> write, for one (scene, camera, frame)."""
    st, cfg, times = job.stages, job.cfg, {}
    t = perf_counter()
    frame = st.load(job.root, unit.scene, unit.camera, unit.frame)
    times["load"] = perf_counter() - t
    t = perf_counter()
    cands = st.candidates(frame, cfg, unit_seed(cfg.seed, unit))
    times["candidates"] = perf_counter() - t
    t = perf_counter()
    labels = st.labels(cands.grasps, frame, job.root, cfg, job.gripper)
    times["labels"] = perf_counter() - t
    t = perf_counter()
    graphs = st.graphs(st.points(frame, cfg), cands.grasps, cfg)
    times["graphs"] = perf_counter() - t
    n = len(cands)
    _check_lengths(unit, n, labels=len(labels), graphs=len(graphs.node_ptr) - 1)
    t = perf_counter()
    sink.write_unit(job.store, unit, run_id=job.run_id, candidates=cands, labels=labels, graphs=graphs,
                    candidate_config_hash=job.candidate_config_hash, label_config_hash=job.label_config_hash,
                    timings=times)
    times["write"] = perf_counter() - t
    return UnitReport(key=unit.key, scene=unit.scene, camera=unit.camera, frame=unit.frame, action="built",
                      num_graphs=n, class_counts=_class_counts(labels.cls), seconds=times)


def relabel_unit(unit: Unit, job: UnitJob) -> UnitReport:
    """Recompute only the labels of a stored unit (its candidates and graphs stay as they are)."""
    st, cfg, times = job.stages, job.cfg, {}
    t = perf_counter()
    frame = st.load(job.root, unit.scene, unit.camera, unit.frame)
    grasps = GraspArray(sink.read_candidates(job.store, unit))
    times["load"] = perf_counter() - t
    t = perf_counter()
    labels = st.labels(grasps, frame, job.root, cfg, job.gripper)
    times["labels"] = perf_counter() - t
    _check_lengths(unit, len(grasps), labels=len(labels))
    t = perf_counter()
    sink.write_labels(job.store, unit, run_id=job.run_id, labels=labels,
                      candidate_config_hash=job.candidate_config_hash, label_config_hash=job.label_config_hash)
    times["write"] = perf_counter() - t
    return UnitReport(key=unit.key, scene=unit.scene, camera=unit.camera, frame=unit.frame, action="relabelled",
                      num_graphs=len(grasps), class_counts=_class_counts(labels.cls), seconds=times)


def run_task(task: tuple, *, job: UnitJob) -> UnitReport:
    """One task of a run: `task` is (unit, build_unit | relabel_unit) (what gtg_data.fanout.run_units maps)."""
    from gtg_data.jit import kernel_threads

    unit, fn = task
    with kernel_threads(job.cfg.run.kernel_threads):
        return fn(unit, job)
