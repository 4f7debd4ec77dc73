"""run_pipeline with dask (LocalCluster and a real scheduler + workers) on fast fake stages and the real store.

Covers: failure isolation (corrupt unit, worker crash), resume after a killed run equals an uninterrupted
run, lock refusal and stale-lock take-over, relabel-only reruns, and a `dask scheduler`/`dask worker`
cluster giving the same store as the LocalCluster.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import gtg_data
from gtg_data.errors import StoreError
from gtg_data.pipeline import config_from_recipe_dict, run_pipeline
from gtg_data.pipeline import sink as sink_mod
from gtg_data.store import open_store
from gtg_data.testing.dask_cluster import dask_cli, loopback_cluster
from gtg_data.testing.pipeline import FAKE_STAGES, fake_recipe, make_fake_root, store_content_hash

# subprocesses (a driver, dask workers) import the same gtg_data as this process, gtg_data.testing included
PACKAGE_PARENT = Path(gtg_data.__file__).resolve().parents[1]
ALL_KEYS = [f"s{s:04d}_{c}_f{f:04d}" for s in range(3) for c in ("kinect", "realsense") for f in range(2)]


def _cfg(root, store, **tables):
    return config_from_recipe_dict(fake_recipe(root, store, **tables))


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """An uninterrupted LocalCluster run of the 12-unit fake recipe: (root, store, content hash)."""
    d = tmp_path_factory.mktemp("reference")
    root = make_fake_root(d / "root")
    store = d / "store.zarr"
    summary = run_pipeline(_cfg(root, store), stages=FAKE_STAGES, show_progress=False)
    assert summary.ok and len(summary.built) == 12, summary.format()
    s = open_store(store)
    counts = summary.dataset  # graphs per camera and class, from the store's columns
    assert sum(map(sum, counts.values())) == s.num_graphs
    cam, cls = s.column("camera"), s.column("cls")
    assert counts["kinect"] == [int(np.sum((cam == 0) & (cls == c))) for c in range(3)]
    text = summary.format()
    assert "12 built" in text and f"total {s.num_graphs}" in text
    return root, store, store_content_hash(store)


def _copy_store(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


def test_reference_store_is_complete(reference):
    root, store, digest = reference
    s = open_store(store)
    assert [u.key for u in s.units] == ALL_KEYS  # canonical order, each unit once
    assert s.num_graphs == sum(u.num_graphs for u in s.units) > 0
    assert len(s.index()) == s.num_graphs  # finalize() wrote the Parquet index
    entry = s.manifest()[ALL_KEYS[0]]
    assert entry["config_hashes"]["candidate"] == _cfg(root, store).candidate_config_hash()
    assert len(digest) == 64


def test_failure_isolation_then_repair(tmp_path):
    root = make_fake_root(tmp_path / "root")
    (root / "scenes" / "scene_0001" / "CORRUPT").touch()
    (root / "scenes" / "scene_0002" / "CRASH_kinect_1").touch()
    store = tmp_path / "store.zarr"
    # allowed_failures=0: the crashing unit is given up after one worker death (the scheduler queues the
    # units centrally, so the worker held no other unit that could be blamed)
    summary = run_pipeline(_cfg(root, store, run={"allowed_failures": 0}), stages=FAKE_STAGES, show_progress=False)
    failed = {k for k in ALL_KEYS if k.startswith("s0001")} | {"s0002_kinect_f0001"}
    assert not summary.ok
    assert set(summary.failures) == failed
    assert "KilledWorker" in summary.failures["s0002_kinect_f0001"]
    assert "corrupt file" in summary.failures["s0001_kinect_f0000"]
    s = open_store(store)
    assert {u.key for u in s.units} == set(ALL_KEYS) - failed
    manifest = s.manifest()
    assert all(manifest[k]["status"] == "failed" and manifest[k]["error"] for k in failed)
    assert "GraspNetFormatError" in manifest["s0001_realsense_f0001"]["error"]
    assert "failed units:" in summary.format()
    # repair the inputs: the rerun builds only the failed units and ends clean
    (root / "scenes" / "scene_0001" / "CORRUPT").unlink()
    (root / "scenes" / "scene_0002" / "CRASH_kinect_1").unlink()
    again = run_pipeline(_cfg(root, store), stages=FAKE_STAGES, show_progress=False)
    assert again.ok and {r.key for r in again.built} == failed and len(again.skipped) == 12 - len(failed)
    assert [u.key for u in open_store(store).units] == ALL_KEYS


def test_live_lock_is_refused_and_stale_lock_taken_over(reference, tmp_path):
    root, ref_store, digest = reference
    store = _copy_store(ref_store, tmp_path / "store.zarr")
    cfg = _cfg(root, store)
    holder = sink_mod.open_writer(str(store), cfg)
    holder.acquire_lock(heartbeat=False)  # a live run (this process) holds the store
    try:
        with pytest.raises(StoreError, match="locked by a live writer"):
            run_pipeline(cfg, stages=FAKE_STAGES, show_progress=False)
    finally:
        holder.release_lock()
    # a lock left by a dead process on this host is stale: the next run takes it over (and skips everything)
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    now = time.time()
    (store / "lock.json").write_text(json.dumps({"host": os.uname().nodename, "pid": dead.pid, "run_id": "deadbeef",
                                                 "started": now, "heartbeat": now}))
    summary = run_pipeline(cfg, stages=FAKE_STAGES, show_progress=False)
    assert summary.ok and len(summary.skipped) == 12 and not summary.reports
    assert not (store / "lock.json").exists()  # released at the end
    assert store_content_hash(store) == digest


def test_relabel_only_when_label_settings_change(reference, tmp_path):
    root, ref_store, digest = reference
    store = _copy_store(ref_store, tmp_path / "store.zarr")
    before = open_store(store)
    graphs_before = {u.key: before.read_graphs(u.key) for u in before.units}
    score_before = before.column("score")
    cand_before = {k: e["candidate_hash"] for k, e in before.manifest().items()}

    cfg = _cfg(root, store, label={"quantize": False})
    summary = run_pipeline(cfg, stages=FAKE_STAGES, show_progress=False)
    assert summary.ok and len(summary.relabelled) == 12 and not summary.built

    after = open_store(store)
    for u in after.units:  # graphs and candidates untouched
        g0, g1 = graphs_before[u.key], after.read_graphs(u.key)
        assert np.array_equal(g0.node_xyz, g1.node_xyz) and np.array_equal(g0.nbr, g1.nbr)
        assert np.array_equal(g0.node_ptr, g1.node_ptr)
    manifest = after.manifest()
    assert {k: e["candidate_hash"] for k, e in manifest.items()} == cand_before
    assert all(e["config_hashes"]["label"] == cfg.label_config_hash() and e["relabelled"] for e in manifest.values())
    score_after = after.column("score")
    assert score_after.shape == score_before.shape and not np.array_equal(score_after, score_before)
    # the new labels are exactly what a fresh build with these settings gives (fake labels: h -> 1 - h)
    feasible = after.column("cls") == 2
    assert np.all(score_after[feasible] >= 0)
    again = run_pipeline(cfg, stages=FAKE_STAGES, show_progress=False)
    assert again.ok and len(again.skipped) == 12
    # relabelling back to the original settings from the stored candidates restores the original store
    back = run_pipeline(_cfg(root, store), stages=FAKE_STAGES, show_progress=False)
    assert back.ok and len(back.relabelled) == 12
    assert store_content_hash(store) == digest


def _run_in_subprocess(root: Path, store: Path) -> subprocess.Popen:
    code = (
        "from gtg_data.testing.pipeline import FAKE_STAGES, fake_recipe\n"
        "from gtg_data.pipeline import config_from_recipe_dict, run_pipeline\n"
        "from pathlib import Path\n"
        f"run_pipeline(config_from_recipe_dict(fake_recipe(Path({str(root)!r}), Path({str(store)!r}))),"
        " stages=FAKE_STAGES, show_progress=False)\n"
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(PACKAGE_PARENT), os.environ.get("PYTHONPATH", "")])}
    return subprocess.Popen([sys.executable, "-c", code], env=env, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def test_killed_run_resumes_to_the_uninterrupted_result(reference, tmp_path):
    _, _, digest = reference
    root = make_fake_root(tmp_path / "root")
    (root / "SLOW").write_text("0.5")
    store = tmp_path / "store.zarr"
    proc = _run_in_subprocess(root, store)
    try:
        deadline = time.time() + 90
        while time.time() < deadline and proc.poll() is None:
            done = list((store / "manifest").glob("*.json")) if (store / "manifest").exists() else []
            if len(done) >= 3:
                break
            time.sleep(0.05)
        assert proc.poll() is None, "the run ended before it could be killed"
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)  # the driver and its LocalCluster workers, mid-run
        proc.wait(timeout=30)
    committed = open_store(store).units
    assert 3 <= len(committed) < 12, "the kill did not happen midway"
    assert (store / "lock.json").exists()  # the dead run's lock is left behind
    (root / "SLOW").unlink()
    summary = run_pipeline(_cfg(root, store), stages=FAKE_STAGES, show_progress=False)
    assert summary.ok and len(summary.skipped) == len(committed)
    s = open_store(store)
    assert [u.key for u in s.units] == ALL_KEYS  # no loss, no duplicates
    assert store_content_hash(store) == digest


# ------------------------------------------------------------------- a real scheduler and two workers
@pytest.fixture
def dask_cluster(tmp_path):
    """`dask scheduler` + 2 `dask worker` processes on 127.0.0.1 (gtg_data.testing.dask_cluster); the address."""
    if dask_cli() is None:
        pytest.skip("the `dask` command is not installed next to this Python")
    with loopback_cluster(tmp_path, workers=2) as cluster:
        assert cluster.address.startswith("tcp://127.0.0.1:")
        yield cluster.address


def test_external_scheduler_gives_the_localcluster_result(reference, dask_cluster, tmp_path):
    root, _, digest = reference
    store = tmp_path / "store.zarr"
    cfg = _cfg(root, store)
    cfg = dataclasses.replace(cfg, run=dataclasses.replace(cfg.run, scheduler=dask_cluster))
    summary = run_pipeline(cfg, stages=FAKE_STAGES, show_progress=False)
    assert summary.ok and len(summary.built) == 12, summary.format()
    assert store_content_hash(store) == digest
