"""Faults of the full-dataset plan, against a real S3 API (moto's server on 127.0.0.1) and a real dask
cluster (`dask scheduler` + 2 `dask worker` processes on loopback), on the fast fake stages:

- a worker killed with SIGKILL while it uploads a unit's arrays: the unit is rebuilt on another worker and
  the store equals an undisturbed build;
- the S3 server stopped mid-run and started again: the run resumes (retries) or fails cleanly; the rerun
  completes it, and nothing half-written is trusted (the store equals an undisturbed build and verifies);
- two writers started at the same moment on one new store: exactly one takes the lock.

Skipped without the `s3` extra (s3fs) and moto's server, or without the `dask` command.
"""

from __future__ import annotations

import dataclasses
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from gtg_data.testing.dask_cluster import dask_cli
from gtg_data.testing.s3 import s3_available

pytestmark = [pytest.mark.skipif(not s3_available(), reason="needs the s3 extra (s3fs) and moto[server]"),
              pytest.mark.skipif(dask_cli() is None, reason="the `dask` command is not installed")]

PACKAGE_PARENT = Path(__file__).resolve().parents[1]
LOAD = {"scenes": "0-1", "cameras": ["kinect"], "frames": "0"}  # 2 units
KEYS = ["s0000_kinect_f0000", "s0001_kinect_f0000"]


@pytest.fixture(scope="module")
def cluster(s3_server, tmp_path_factory):
    from gtg_data.testing.dask_cluster import loopback_cluster

    with loopback_cluster(tmp_path_factory.mktemp("dask"), workers=2, env=s3_server.env()) as c:
        yield c


def _cfg(root, store, scheduler, **run):
    from gtg_data.pipeline import config_from_recipe_dict
    from gtg_data.testing.pipeline import fake_recipe

    cfg = config_from_recipe_dict(fake_recipe(root, store, load=LOAD, run={"retries": 1, **run}))
    return dataclasses.replace(cfg, run=dataclasses.replace(cfg.run, scheduler=scheduler))


@pytest.fixture(scope="module")
def reference(cluster, tmp_path_factory):
    """An undisturbed build of the 2-unit fake recipe on local disk by the same cluster: (root, hash)."""
    from gtg_data.pipeline import run_pipeline
    from gtg_data.testing.pipeline import FAKE_STAGES, make_fake_root, store_content_hash

    tmp = tmp_path_factory.mktemp("reference")
    root = make_fake_root(tmp / "root", scenes=(0, 1))
    summary = run_pipeline(_cfg(root, tmp / "store.zarr", cluster.address), stages=FAKE_STAGES, show_progress=False)
    assert summary.ok and len(summary.built) == len(KEYS), summary.format()
    return root, store_content_hash(tmp / "store.zarr")


def _unit_upload(op, environ) -> str | None:
    """The unit key of a PUT of a unit's array shard (units/<key>/.../c/...), else None."""
    path = environ.get("PATH_INFO", "")
    if op != "PUT" or "/units/" not in path or "/c/" not in path:
        return None
    return path.split("/units/", 1)[1].split("/", 1)[0]


def test_worker_killed_mid_unit_is_rebuilt_elsewhere(s3, cluster, reference):
    from gtg_data.pipeline import run_pipeline
    from gtg_data.testing.pipeline import FAKE_STAGES, store_content_hash
    from gtg_data.testing.s3 import client_pid

    root, digest = reference
    url = f"s3://{s3.make_bucket()}/store.zarr"
    workers = set(cluster.worker_pids())
    killed: list[tuple[int, str]] = []

    def kill_uploader(op, environ):  # SIGKILL the worker process uploading the first unit's arrays
        key = _unit_upload(op, environ)
        if key is None or killed:
            return
        pid = client_pid(environ["REMOTE_PORT"])
        if pid in workers:
            killed.append((pid, key))
            os.kill(pid, signal.SIGKILL)

    s3.on_request(kill_uploader)
    summary = run_pipeline(_cfg(root, url, cluster.address), stages=FAKE_STAGES, show_progress=False)
    s3.on_request(None)
    assert killed, "no worker upload was seen"
    assert summary.ok and sorted(r.key for r in summary.built) == KEYS, summary.format()
    assert store_content_hash(url) == digest


def test_s3_outage_mid_run_resumes_or_fails_cleanly(s3, cluster, reference):
    from gtg_data.pipeline import run_pipeline
    from gtg_data.store import open_store
    from gtg_data.store.tools.verify import verify_store
    from gtg_data.testing.pipeline import FAKE_STAGES, store_content_hash

    root, digest = reference
    url = f"s3://{s3.make_bucket()}/store.zarr"
    started = threading.Event()

    def outage_on_upload(op, environ):  # the server goes away while a unit is half uploaded
        if _unit_upload(op, environ) and not started.is_set():
            started.set()
            s3.outage(4.0)

    s3.on_request(outage_on_upload)
    try:
        first = run_pipeline(_cfg(root, url, cluster.address), stages=FAKE_STAGES, show_progress=False)
        first_ok = first.ok
    except Exception as exc:  # failing cleanly: an error naming the store, not a hang
        first_ok = False
        assert "store.zarr" in str(exc) or "s3" in str(exc).lower(), exc
    s3.on_request(None)
    assert started.is_set()
    deadline = time.time() + 20
    while not s3.running and time.time() < deadline:
        time.sleep(0.2)
    if not first_ok:
        again = run_pipeline(_cfg(root, url, cluster.address), stages=FAKE_STAGES, show_progress=False)
        assert again.ok, again.format()
    store = open_store(url)
    assert [u.key for u in store.units] == KEYS
    assert store_content_hash(url) == digest
    assert verify_store(url, show_progress=False).ok


_WRITER = """
import sys, time
from gtg_data.errors import StoreError
from gtg_data.store import StoreWriter
url, go = sys.argv[1], float(sys.argv[2])
while time.time() < go:
    time.sleep(0.001)
try:  # a new store: the writer that creates it takes the lock first (the other is refused here or at acquire)
    w = StoreWriter(url, source={"root": "", "kind": "synthetic"})
    w.acquire_lock()
except StoreError as exc:
    print("REFUSED", exc)
    sys.exit(3)
print("LOCKED", w.run_id)
sys.stdout.flush()
time.sleep(3)
w.release_lock()
"""


def test_two_writers_started_at_once_exactly_one_proceeds(s3, tmp_path):
    url = f"s3://{s3.make_bucket()}/store.zarr"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(PACKAGE_PARENT), os.environ.get("PYTHONPATH", "")])}
    go = time.time() + 12  # both processes are imported and waiting by then; then they race
    procs = [subprocess.Popen([sys.executable, "-c", _WRITER, url, str(go)], env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT, text=True) for _ in range(2)]
    outs = [p.communicate(timeout=120)[0] for p in procs]
    codes = sorted(p.returncode for p in procs)
    assert codes == [0, 3], outs
    refused = next(o for o in outs if "REFUSED" in o)
    assert "locked" in refused
