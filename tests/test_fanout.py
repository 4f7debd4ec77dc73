"""gtg_data.fanout.run_units (the one unit runner) under both failure policies, in this process, on threads and
on a dask LocalCluster (a failing task, a worker crash, cancel-on-first-error), and gtg_data.unit_plan's
handling of frames that are not on disk."""

from __future__ import annotations

import time

import pytest

from gtg_data.fanout import resolve_scheduler, run_units
from gtg_data.store.format.layout import UnitSpec
from gtg_data.testing.fanout import sample_task
from gtg_data.testing.roots import build_root
from gtg_data.unit_plan import enumerate_units, plan_units

TASKS = [("ok", 1), ("fail", "bad unit"), ("ok", 3)]


@pytest.mark.parametrize("scheduler", ["inline", "threads"])
def test_record_returns_the_others_and_the_error_in_task_order(scheduler):
    seen = []
    out = run_units(sample_task, TASKS, workers=2, scheduler=scheduler, on_error="record", progress=False,
                    on_done=seen.append)
    assert [o.task for o in out] == TASKS
    assert [o.result for o in out] == [2, None, 6]
    assert [o.ok for o in out] == [True, False, True]
    assert out[1].error == "ValueError: bad unit"
    assert "ValueError: bad unit" in out[1].traceback and "sample_task" in out[1].traceback
    assert sorted(str(o.task[1]) for o in seen) == ["1", "3", "bad unit"]  # on_done saw every task once


@pytest.mark.parametrize("scheduler", ["inline", "threads"])
def test_raise_propagates_the_error_and_runs_nothing_after_it(scheduler, tmp_path):
    marks = [tmp_path / f"m{i}" for i in range(4)]
    tasks = [("fail", "first"), *[("mark", str(m), 0.3) for m in marks]]
    with pytest.raises(ValueError, match="first"):
        run_units(sample_task, tasks, workers=1, scheduler=scheduler, on_error="raise", progress=False)
    assert not any(m.exists() for m in marks)  # one worker: the failure came first, the rest was cancelled


def test_retries_and_events_inline():
    calls = []
    out = run_units(sample_task, [("ok", 5), ("fail", "always")], scheduler="inline", retries=2, progress=False,
                    events=calls.append)
    assert out[0].result == 10 and out[1].error == "ValueError: always"
    assert calls == [{"task": "ok"}] + [{"task": "fail"}] * 3  # the failing task was tried 1 + 2 times


def test_on_error_and_scheduler_are_checked(monkeypatch):
    with pytest.raises(ValueError, match="on_error"):
        run_units(sample_task, TASKS, scheduler="inline", on_error="ignore")
    monkeypatch.delenv("DASK_SCHEDULER_ADDRESS", raising=False)
    assert resolve_scheduler(None, 0) == "local" and resolve_scheduler(None, None) == "inline"
    assert resolve_scheduler("tcp://h:1", None) == "tcp://h:1" and resolve_scheduler("threads", 0) == "threads"
    monkeypatch.setenv("DASK_SCHEDULER_ADDRESS", "tcp://env:2")
    assert resolve_scheduler(None, None) == "tcp://env:2" and resolve_scheduler("inline", 0) == "inline"


def test_dask_records_a_failure_and_a_worker_crash(monkeypatch):
    monkeypatch.delenv("DASK_SCHEDULER_ADDRESS", raising=False)
    tasks = [("ok", 1), ("crash",), ("fail", "bad unit"), ("ok", 4)]
    events, phases = [], {}
    out = run_units(sample_task, tasks, workers=1, on_error="record", allowed_failures=0, progress=False,
                    events=events.append, phases=phases)
    assert [o.result for o in out] == [2, None, None, 8]
    assert out[1].error.startswith("KilledWorker: the worker process died")
    assert out[2].error == "ValueError: bad unit" and "bad unit" in out[2].traceback
    assert {"task": "ok"} in events  # the tasks' reports came back through the distributed Queue
    assert set(phases) == {"cluster start", "units", "cluster stop"}


def test_dask_raise_cancels_the_tasks_left(monkeypatch, tmp_path):
    monkeypatch.delenv("DASK_SCHEDULER_ADDRESS", raising=False)
    marks = [tmp_path / f"m{i}" for i in range(4)]
    tasks = [("fail", "first"), *[("mark", str(m), 1.0) for m in marks]]
    with pytest.raises(ValueError, match="first"):
        run_units(sample_task, tasks, workers=1, on_error="raise", progress=False)
    time.sleep(1.5)  # long enough for a task that was wrongly left running to finish
    # one worker, one task at a time: at most the task it had taken when the error came back ran
    assert sum(m.exists() for m in marks) <= 1


def test_planner_missing_frames_error_or_skip(tmp_path):
    root = build_root(tmp_path / "root", frames=(0, 1))
    assert plan_units(root, scenes=[0], frames=None).units == (UnitSpec(0, "kinect", 0), UnitSpec(0, "kinect", 1))
    with pytest.raises(ValueError, match=r"scene 0 camera kinect: frame\(s\) \[7\] not on disk"):
        plan_units(root, scenes=[0], frames=[1, 7])
    plan = plan_units(root, scenes=[0], frames=[7, 1, 1], missing="skip")
    assert plan.units == (UnitSpec(0, "kinect", 1),) and plan.missing == (UnitSpec(0, "kinect", 7),)
    with pytest.raises(ValueError, match="missing"):
        plan_units(root, scenes=[0], missing="ignore")
    assert enumerate_units([1, 0], ["realsense", "kinect"], [0, 0]) == [
        UnitSpec(0, "kinect", 0), UnitSpec(0, "realsense", 0), UnitSpec(1, "kinect", 0), UnitSpec(1, "realsense", 0)]


def test_pipeline_inline_records_a_failed_unit_and_goes_on(tmp_path):
    """`gtg-data run --scheduler inline`: the pipeline's policy (record and go on) holds in this process too."""
    from gtg_data.pipeline import config_from_recipe_dict, run_pipeline
    from gtg_data.store import open_store
    from gtg_data.testing.pipeline import FAKE_STAGES, fake_recipe, make_fake_root

    root = make_fake_root(tmp_path / "root", scenes=(0, 1))
    (root / "scenes" / "scene_0001" / "CORRUPT").touch()
    store = tmp_path / "store.zarr"
    cfg = config_from_recipe_dict(fake_recipe(root, store, load={"scenes": "0-1"}, run={"scheduler": "inline"}))
    summary = run_pipeline(cfg, stages=FAKE_STAGES, show_progress=False)
    failed = {k for k in (u.key for u in cfg.load.units()) if k.startswith("s0001")}
    assert set(summary.failures) == failed and all("corrupt file" in m for m in summary.failures.values())
    assert {u.key for u in open_store(store).units} == {u.key for u in cfg.load.units()} - failed
    assert all(e["status"] == "failed" and e["error"] for k, e in open_store(store).manifest().items() if k in failed)


def test_localcluster_workers_keep_glibcs_dynamic_malloc_thresholds(monkeypatch):
    """distributed's default MALLOC_TRIM_THRESHOLD_ (fixing glibc's mmap threshold: every NumPy temporary a fresh
    mmap) is left out of the workers' environment; its one-thread BLAS/OpenMP settings and a user's own value stay."""
    import os

    import dask

    from gtg_data.cluster import dask_client, worker_environ

    monkeypatch.delenv("DASK_SCHEDULER_ADDRESS", raising=False)
    monkeypatch.delenv("MALLOC_TRIM_THRESHOLD_", raising=False)
    environ = worker_environ()
    assert "MALLOC_TRIM_THRESHOLD_" not in environ and str(environ["OMP_NUM_THREADS"]) == "1"
    with dask.config.set({"distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": 1 << 20}):
        assert worker_environ()["MALLOC_TRIM_THRESHOLD_"] == 1 << 20
    with dask_client(workers=1) as client:
        trim = list(client.run(os.getenv, "MALLOC_TRIM_THRESHOLD_").values())
        omp = list(client.run(os.getenv, "OMP_NUM_THREADS").values())
    assert trim == [None] and omp == ["1"]
    assert dask.config.get("distributed.nanny.pre-spawn-environ")["MALLOC_TRIM_THRESHOLD_"] == 65536  # restored


def test_workers_of_an_existing_cluster_relax_the_fixed_mmap_threshold():
    import os
    import subprocess
    import sys

    code = "from gtg_data.cluster import relax_malloc_thresholds as r; print(r())"
    env = {k: v for k, v in os.environ.items() if not k.startswith("MALLOC_")}
    run = lambda extra: subprocess.run([sys.executable, "-c", code], env={**env, **extra}, capture_output=True,  # noqa: E731
                                       text=True, timeout=300).stdout.strip()
    assert run({"MALLOC_TRIM_THRESHOLD_": "65536"}) == ("True" if sys.platform.startswith("linux") else "False")
    assert run({}) == "False"  # a plain process keeps glibc's dynamic thresholds
    assert run({"MALLOC_TRIM_THRESHOLD_": "65536", "MALLOC_MMAP_THRESHOLD_": "1048576"}) == "False"  # the user's own
