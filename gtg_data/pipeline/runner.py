"""run_pipeline: plan the units of a recipe against the store, run them through gtg_data.fanout.run_units, record
the outcome."""

from __future__ import annotations

import functools
import logging
from contextlib import contextmanager
from dataclasses import dataclass, field
from time import perf_counter

from gtg_data.errors import GtgDataError, StoreError
from gtg_data.fanout import Outcome, describe_failure, run_units  # noqa: F401 - describe_failure: re-exported
from gtg_data.pipeline import sink
from gtg_data.pipeline.config import PipelineConfig, RunConfig
from gtg_data.pipeline.stages import DEFAULT_STAGES, StageFunctions, warm_up
from gtg_data.pipeline.summary import RunSummary
from gtg_data.pipeline.tasks import UnitJob, UnitReport, build_unit, relabel_unit, run_task
from gtg_data.pipeline.units import Unit

log = logging.getLogger(__name__)


@dataclass(frozen=True, kw_only=True)
class Plan:
    """What a run does with each unit of the recipe."""

    build: list[Unit] = field(default_factory=list)  # not stored, failed before, or other candidate_config_hash
    relabel: list[Unit] = field(default_factory=list)  # same candidate_config_hash, other label_config_hash
    skip: list[Unit] = field(default_factory=list)  # committed with both hashes equal


def plan_units(units: list[Unit], entries: dict[str, sink.Entry], *, candidate_config_hash: str,
               label_config_hash: str, force: bool = False) -> Plan:
    """Split `units` by comparing the store's committed manifest entries with this run's two hashes."""
    plan = Plan()
    for u in units:
        e = entries.get(u.key)
        if force or e is None or not e.committed or e.candidate_config_hash != candidate_config_hash:
            plan.build.append(u)
        elif e.label_config_hash != label_config_hash:
            plan.relabel.append(u)
        else:
            plan.skip.append(u)
    return plan


@contextmanager
def _held_lock(writer):
    """Hold the store lock for the body (the writer refreshes its heartbeat in a thread); always release."""
    writer.acquire_lock(heartbeat=True)
    try:
        yield writer.run_id
    finally:
        writer.release_lock()


def resolve_root(cfg: PipelineConfig) -> PipelineConfig:
    """The root this run reads, checked before any cluster starts; no stage ever writes into a root it reads.

    With [synth] enabled the run synthesizes into `synth.out` (a new or empty folder, or one written by
    gtg-data synth) and reads that; a different `root` as well is refused. Otherwise `root` must be an
    existing GraspNet root (local paths are checked here; URLs by the reader).
    """
    import dataclasses
    from pathlib import Path

    from gtg_data.errors import GraspNetFormatError
    from gtg_data.synth.dataset import is_synthetic_root

    if cfg.synth.enabled:
        out = str(cfg.synth.out or "")
        if not out:
            raise ValueError(
                "the recipe enables [synth] but names no folder to synthesize into: pass --synth-out DIR (a new "
                "folder the run owns) to synthesize there, or --no-synth to read --root as it is"
                + (f" ({cfg.root})" if cfg.root else ""))
        if cfg.root and Path(cfg.root).expanduser().resolve() != Path(out).expanduser().resolve():
            raise ValueError(f"--root {cfg.root} and --synth-out {out} differ: synthesis never writes into a root "
                             "the run reads; give --synth-out to synthesize, or --no-synth with --root to read")
        p = Path(out)
        if p.exists() and (not p.is_dir() or (any(p.iterdir()) and not is_synthetic_root(p))):
            raise GraspNetFormatError(p, "exists and was not written by gtg-data synth; synthesis writes only into a "
                                         "new or empty folder (or one it wrote before): choose another --synth-out")
        return dataclasses.replace(cfg, root=out)
    if not cfg.root:
        raise ValueError("no GraspNet root: set `root` in the recipe or pass --root")
    if "://" not in str(cfg.root):
        p = Path(cfg.root).expanduser()
        if not p.is_dir():
            raise GraspNetFormatError(p, "GraspNet root does not exist (to synthesize one, pass --synth-out DIR)")
        if not (p / "scenes").is_dir():
            raise GraspNetFormatError(p / "scenes", "missing: this is not a GraspNet root")
    return cfg


def _synthesize_if_needed(cfg: PipelineConfig) -> None:
    """The [synth] table: write synthetic scenes 0..num_scenes-1 into cfg.root (= synth.out, checked by
    resolve_root), only those not there yet.

    The synthesizer seeds each scene from (synth seed, scene id), so scenes written in separate calls equal
    scenes written together.
    """
    from pathlib import Path

    from gtg_data.synth import synthesize

    s = cfg.synth
    scenes_dir = Path(cfg.root) / "scenes"
    missing = [i for i in range(int(s.num_scenes)) if not (scenes_dir / f"scene_{i:04d}").is_dir()]
    if not missing:
        log.info("synthetic root %s already has scenes 0..%d", cfg.root, s.num_scenes - 1)
        return
    log.info("synthesizing scene(s) %s (%d frame(s)) into %s", missing, s.frames, cfg.root)
    runs: list[list[int]] = []
    for i in missing:  # contiguous runs of missing ids, one synthesize call each
        if runs and runs[-1][-1] == i - 1:
            runs[-1].append(i)
        else:
            runs.append([i])
    for run in runs:
        synthesize(cfg.root, num_scenes=len(run), frames=int(s.frames), seed=int(s.seed),
                   cameras=tuple(cfg.load.cameras), noise=bool(s.noise), first_scene=run[0])


def _absolute_paths(cfg: PipelineConfig) -> PipelineConfig:
    """Local root/store paths made absolute, so workers with another working directory find them."""
    import dataclasses
    from pathlib import Path

    def fix(p: str) -> str:
        return p if "://" in p else str(Path(p).expanduser().resolve())

    return dataclasses.replace(cfg, root=fix(str(cfg.root)), store=fix(str(cfg.store)))


def run_pipeline(cfg: PipelineConfig, *, force: bool = False, stages: StageFunctions = DEFAULT_STAGES,
                 show_progress: bool | None = None) -> RunSummary:
    """Build (or complete, or relabel) the store `cfg.store` from the GraspNet root `cfg.root`.

    One task per unit (gtg_data.fanout.run_units: a dask LocalCluster, `run.scheduler`, or "inline" in this
    process); a unit that fails (exception, or a worker crash -> KilledWorker) after
    `run.retries` retries is recorded in the manifest with its error and the others go on. Returns the
    summary; `summary.ok` is False when any unit failed.
    """
    from gtg_data.labels import load_gripper

    # loaded once: a bad gripper fails here, not in every task, and the tasks label with this very object
    gripper = load_gripper(cfg.label.gripper)
    cfg = resolve_root(cfg)  # the root exists (or synthesis has a folder of its own) before any cluster starts
    if not cfg.store:
        raise ValueError("no output store: set `store` in the recipe or pass --store")
    cfg = _absolute_paths(cfg)
    t_start = perf_counter()
    phases: dict[str, float] = {}
    if cfg.synth.enabled:
        _synthesize_if_needed(cfg)
        phases["synth"] = perf_counter() - t_start
    units = cfg.load.units()
    ch, lh = cfg.candidate_config_hash(), cfg.label_config_hash(gripper)
    writer = sink.open_writer(cfg.store, cfg)
    reports: list[UnitReport] = []
    failures: dict[str, str] = {}
    with _held_lock(writer) as run_id:
        entries = sink.entries(writer)
        plan = plan_units(units, entries, candidate_config_hash=ch, label_config_hash=lh, force=force)
        wanted = {u.key for u in units}
        other = sorted(k for k, e in entries.items() if e.committed and k not in wanted and e.candidate_config_hash != ch)
        if other:
            log.warning("store %s holds %d committed unit(s) outside this recipe built with other candidate/graph "
                        "settings (e.g. %s); they stay as they are", cfg.store, len(other), other[0])
        log.info("%d unit(s): %d to build, %d to relabel, %d already committed",
                 len(units), len(plan.build), len(plan.relabel), len(plan.skip))
        todo = [(u, build_unit) for u in plan.build] + [(u, relabel_unit) for u in plan.relabel]
        if todo:
            job = UnitJob(cfg=cfg, root=str(cfg.root), store=str(cfg.store), candidate_config_hash=ch, label_config_hash=lh,
                          run_id=run_id, gripper=gripper, stages=stages)
            reports, failures = _execute(writer, todo, job, cfg.run, show_progress, phases)
        t = perf_counter()
        sink.finalize(writer, show_progress)
        phases["finalize"] = perf_counter() - t
    return RunSummary(
        store=str(cfg.store), units=len(units), reports=reports, failures=failures,
        skipped=[u.key for u in plan.skip], wall_s=perf_counter() - t_start,
        dataset=sink.dataset_counts(cfg.store), phases=phases,
    )


def _execute(writer, todo, job: UnitJob, run: RunConfig, show_progress, phases: dict):
    """Run the tasks through the one runner with the pipeline's policy: a failed unit (after `run.retries`
    retries; a worker crash is a KilledWorker) is recorded in the store's manifest and the run goes on."""
    reports: list[UnitReport] = []
    failures: dict[str, str] = {}

    def done(outcome: Outcome) -> None:
        unit = outcome.task[0]
        if outcome.ok:
            reports.append(outcome.result)
        else:
            failures[unit.key] = outcome.error
            log.warning("unit %s failed: %s", unit.key, outcome.error)
            try:
                sink.record_failure(writer, unit, message=outcome.error, traceback=outcome.traceback)
            except (StoreError, GtgDataError, OSError) as rec_exc:
                log.error("could not record the failure of %s in the manifest: %s", unit.key, rec_exc)
        writer.check_lock()  # lock removed or taken: stop here (the tasks left are cancelled and commit nothing)

    run_units(functools.partial(run_task, job=job), todo, workers=run.workers, scheduler=run.scheduler or None,
              on_error="record", progress=show_progress, desc="units", unit="unit", retries=int(run.retries),
              allowed_failures=int(run.allowed_failures), memory_limit=run.memory_limit,
              setup=functools.partial(warm_up, job.stages), on_done=done, phases=phases)
    return reports, failures
