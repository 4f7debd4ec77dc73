"""The writer lock under a hostile user: `--break-lock` refuses a live holder unless --force, and a writer
whose lock was broken or taken commits nothing more."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from gtg_data.cli.main import main
from gtg_data.errors import StoreError
from gtg_data.store import StoreWriter, break_lock, open_store, read_lock
from gtg_data.store.format.lock import LockInfo, holder_alive
from gtg_data.store.format.manifest import list_record_keys
from gtg_data.testing.graphs import as_unit, random_unit


def _write_lock(url, **fields):
    now = time.time()
    d = {"host": socket.gethostname(), "pid": 1, "run_id": "other", "started": now, "heartbeat": now, **fields}
    (url / "lock.json").write_text(json.dumps(d))


def _dead_pid() -> int:
    p = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    return int(p.stdout)


def test_break_lock_refuses_a_live_holder_unless_forced(tmp_path, capsys):
    url = tmp_path / "s"
    w = StoreWriter(str(url))
    w.acquire_lock(heartbeat=False)
    # same host, process alive, heartbeat old: still alive (a busy writer may beat late)
    info = read_lock(w.fs)
    old = LockInfo(host=info.host, pid=info.pid, run_id=info.run_id, started=info.started, heartbeat=time.time() - 3600)
    assert holder_alive(old)[0]
    assert main(["info", str(url), "--break-lock"]) == 2
    assert "refusing to break the lock of a live writer" in capsys.readouterr().err
    assert read_lock(w.fs).run_id == w.run_id
    # same host, process gone: breakable
    _write_lock(url, pid=_dead_pid())
    assert main(["info", str(url), "--break-lock"]) == 0 and read_lock(w.fs) is None
    # another host: fresh heartbeat refused, old heartbeat breakable
    _write_lock(url, host="elsewhere", heartbeat=time.time() - 5)
    with pytest.raises(StoreError, match="live writer.*host elsewhere"):
        break_lock(w.fs)
    _write_lock(url, host="elsewhere", heartbeat=time.time() - 3600)
    assert break_lock(w.fs).host == "elsewhere" and read_lock(w.fs) is None
    # --force removes a live one
    _write_lock(url, host="elsewhere")
    assert main(["info", str(url), "--break-lock", "--force"]) == 0 and read_lock(w.fs) is None


@pytest.mark.parametrize("how", ["removed", "taken"])
def test_a_writer_whose_lock_is_broken_commits_nothing_more(tmp_path, how):
    url = tmp_path / "s"
    rng = np.random.default_rng(0)
    w = StoreWriter(str(url), heartbeat_s=0.05)
    w.acquire_lock()
    w.write_unit((0, "kinect", 0), **as_unit(random_unit(rng, 5)))
    task = StoreWriter(str(url), run_id=w.run_id)  # a dask task's writer of the same run
    task.write_unit((0, "kinect", 1), **as_unit(random_unit(rng, 5)))
    if how == "removed":
        break_lock(w.fs, force=True)
    else:
        _write_lock(url, run_id="intruder", pid=_dead_pid())
        StoreWriter(str(url)).acquire_lock(heartbeat=False)  # another run takes the (now stale) lock over
    deadline = time.time() + 5
    while w._lock.lost is None and time.time() < deadline:  # the heartbeat notices
        time.sleep(0.02)
    assert w._lock.lost is not None
    for writer, unit in ((w, (0, "kinect", 2)), (task, (0, "kinect", 3))):
        with pytest.raises(StoreError, match="lost the lock|no longer locked|now locked by"):
            writer.write_unit(unit, **as_unit(random_unit(rng, 5)))
    with pytest.raises(StoreError):
        w.write_failure((0, "kinect", 4), "RuntimeError: x")
    with pytest.raises(StoreError):
        w.finalize(show_progress=False)
    if how == "removed":  # the lock stays lost for this run, even if the file is gone and nobody holds it
        with pytest.raises(StoreError):
            w.heartbeat()
    assert list_record_keys(w.fs) == ["s0000_kinect_f0000", "s0000_kinect_f0001"]
    w.release_lock()
    assert [u.key for u in open_store(str(url)).units] == ["s0000_kinect_f0000", "s0000_kinect_f0001"]


def test_a_run_whose_lock_is_broken_stops_with_an_error(tmp_path):
    import threading

    from gtg_data.pipeline import config_from_recipe_dict, run_pipeline
    from gtg_data.testing.pipeline import FAKE_STAGES, fake_recipe, make_fake_root

    root = make_fake_root(tmp_path / "root")
    (root / "SLOW").write_text("0.5")  # every unit takes 0.5 s: time to break the lock midway
    store = tmp_path / "store.zarr"
    cfg = config_from_recipe_dict(fake_recipe(root, store))
    broken = {}

    def breaker():
        deadline = time.time() + 120
        while time.time() < deadline:
            if (store / "manifest").is_dir() and any((store / "manifest").glob("*.json")):
                from gtg_data.store.format.fs import StoreFS

                broken["at"] = len(list((store / "manifest").glob("*.json")))
                break_lock(StoreFS(str(store)), force=True)
                broken["records"] = sorted(p.name for p in (store / "manifest").glob("*.json"))
                return
            time.sleep(0.05)

    t = threading.Thread(target=breaker)
    t.start()
    with pytest.raises(StoreError, match="lost the lock|no longer locked"):
        run_pipeline(cfg, stages=FAKE_STAGES, show_progress=False)
    t.join()
    after = sorted(p.name for p in (store / "manifest").glob("*.json"))
    # units in flight when the lock went may have passed their last check; nothing is committed after that
    assert len(after) < 12 and len(after) <= len(broken["records"]) + 2


def test_a_store_created_between_the_writers_looks_is_opened_not_called_foreign(tmp_path, monkeypatch):
    """Two writers creating one store: the loser may look for gtg_meta.json just before the winner writes it
    and for lock.json just after the winner released its creation lock. It must open the new store (and be
    refused by the run lock later), not call it "not a gtg-data store"."""
    from gtg_data.store.format.fs import StoreFS
    from gtg_data.store.format.layout import META_FILE

    url = tmp_path / "s"
    StoreWriter(str(url))  # the winner: a complete new store, its creation lock released
    real_exists = StoreFS.exists
    looks = []

    def first_look_misses_the_metadata(self, rel=""):
        if rel == META_FILE:
            looks.append(rel)
            if len(looks) == 1:
                return False  # the loser's first look came before the winner's write
        return real_exists(self, rel)

    monkeypatch.setattr(StoreFS, "exists", first_look_misses_the_metadata)
    loser = StoreWriter(str(url))
    assert loser.meta.config_hash and len(looks) >= 2
    monkeypatch.undo()
    (url / "notes.txt").write_text("x")
    (url / "gtg_meta.json").unlink()
    with pytest.raises(StoreError, match="is not a gtg-data store"):
        StoreWriter(str(url))
