"""Dataset store: round trip, commit protocol, failures, locking, versions, relabelling, index and stats."""

from __future__ import annotations

import json
import os
import pickle
import socket
import subprocess
import sys
import time
import uuid
from pathlib import Path

import numpy as np
import pytest

from gtg_data.errors import SchemaError, StoreError
from gtg_data.graphs import CSRGraphs
from gtg_data.store import Store, StoreMeta, StoreWriter, break_lock, open_store, read_lock
from gtg_data.store.format.layout import FORMAT_VERSION
from gtg_data.store.format.meta import MANIFEST_FIELDS, OPTIONAL_MANIFEST_FIELDS, OPTIONAL_META_FIELDS
from gtg_data.testing.graphs import STORE_UNITS, as_unit, fill_store, random_unit, small_layout

SCHEMAS = Path(__file__).resolve().parents[1] / "schemas"
SMALL = small_layout()  # many chunks and shards


@pytest.fixture(params=["local", "memory"])
def url(request, tmp_path):
    if request.param == "local":
        return str(tmp_path / "store")
    return f"memory://gtg-test-{uuid.uuid4().hex}"


def test_round_trip(url):
    w, written = fill_store(url)
    w.finalize(show_progress=False)
    s = open_store(url)
    order = sorted(STORE_UNITS)
    assert [(u.scene, u.camera, u.frame) for u in s.units] == order
    assert s.num_graphs == sum(len(written[u][0]) for u in STORE_UNITS)
    assert s.chunk_graphs == 16
    all_graphs, all_score, all_source = [], [], []
    for u in s.units:
        grasps, prov, labels, graphs = written[(u.scene, u.camera, u.frame)]
        back = s.read_graphs(u.key)
        assert back.equals(graphs)
        if u.num_graphs > 3:
            assert s.read_graphs(u.key, 2, u.num_graphs - 1).equals(graphs.take(np.arange(2, u.num_graphs - 1)))
        cols = s.read_columns(u.key, ["grasp", "score", "cls", "source", "object_width", "antipodal_half", "camera"])
        np.testing.assert_array_equal(cols["grasp"], grasps.array)
        np.testing.assert_array_equal(cols["score"], labels["score"])
        np.testing.assert_array_equal(cols["cls"], labels["cls"])
        np.testing.assert_array_equal(cols["source"], prov["source"])
        np.testing.assert_array_equal(cols["object_width"], prov["object_width"].astype(np.float32))
        assert not cols["antipodal_half"].any()  # absent provenance column: filled with False
        assert (cols["camera"] == ("kinect", "realsense").index(u.camera)).all()
        all_graphs.append(graphs)
        all_score.append(labels["score"])
        all_source.append(prov["source"])
    every = CSRGraphs.concat(all_graphs)
    np.testing.assert_array_equal(s.column("score"), np.concatenate(all_score))
    np.testing.assert_array_equal(s.column("num_nodes"), every.num_nodes)
    # global rows across unit boundaries
    assert s.read_rows(30, 120).equals(every.take(np.arange(30, 120)))
    assert s.read_rows(0, s.num_graphs).equals(every)
    unit, row = s.locate(100)
    assert s.read_graphs(unit.key, row, row + 1).equals(every.take([100]))
    # Parquet index consistent with the arrays
    idx = s.index().to_pandas()
    assert len(idx) == s.num_graphs and (idx["gid"].to_numpy() == np.arange(s.num_graphs)).all()
    np.testing.assert_array_equal(idx["score"].to_numpy(), s.column("score"))
    np.testing.assert_array_equal(idx["source"].to_numpy(), np.concatenate(all_source))
    np.testing.assert_array_equal(idx["num_nodes"].to_numpy(), every.num_nodes)
    for gid in (0, 57, s.num_graphs - 1):
        r = idx.iloc[gid]
        u = s.unit(r["unit"])
        assert u.row_start + r["row"] == gid
        assert s.node_ptr(u.key)[r["row"]] == r["node_start"]
    stats = s.stats()
    assert stats["class_counts"]["all"]["collision"] == int((s.column("cls") == 0).sum())
    cam = s.column("camera")
    assert sum(stats["score_histogram"]["kinect"]) == int((cam == 0).sum())
    assert stats["nodes_per_graph"]["total"] == int(every.node_ptr[-1])
    assert s.meta.counts == {"units_committed": 5, "units_failed": 0, "graphs": s.num_graphs,
                             "nodes": int(every.node_ptr[-1])}
    assert s.meta.source == {"root": "/data/graspnet", "kind": "real"}


def test_uncommitted_unit_is_invisible_and_retried(tmp_path, monkeypatch):
    url = str(tmp_path / "s")
    w, _ = fill_store(url)
    rng = np.random.default_rng(9)
    data = random_unit(rng, 12)
    real_write_json = w.fs.write_json

    def crash(rel, obj):
        raise RuntimeError("worker killed")

    monkeypatch.setattr(w.fs, "write_json", crash)
    with pytest.raises(RuntimeError):
        w.write_unit((7, "kinect", 3), **as_unit(data))
    assert (tmp_path / "s" / "units" / "s0007_kinect_f0003" / "graphs").is_dir()  # data on disk...
    s = Store(url)
    assert "s0007_kinect_f0003" not in [u.key for u in s.units]  # ...but not visible
    with pytest.raises(StoreError, match="not committed"):
        s.read_graphs("s0007_kinect_f0003")
    monkeypatch.setattr(w.fs, "write_json", real_write_json)
    data2 = random_unit(rng, 9)
    w.write_unit((7, "kinect", 3), **as_unit(data2))
    s.refresh()
    assert s.read_graphs("s0007_kinect_f0003").equals(data2[3])
    assert s.unit("s0007_kinect_f0003").num_graphs == 9


def test_failure_entries(tmp_path):
    url = str(tmp_path / "s")
    w, _ = fill_store(url)
    try:
        raise ValueError("depth image is empty")
    except ValueError as exc:
        w.write_failure((0, "kinect", 0), exc)  # a committed unit that fails on rerun
    s = Store(url)
    entry = s.manifest()["s0000_kinect_f0000"]
    assert entry["status"] == "failed" and entry["error"] == "ValueError: depth image is empty"
    assert "Traceback" in entry["traceback"] and entry["num_graphs"] == 0
    assert "s0000_kinect_f0000" not in [u.key for u in s.units]
    assert not (tmp_path / "s" / "units" / "s0000_kinect_f0000").exists()
    stats = w.finalize(show_progress=False)
    assert stats["units"] == {"committed": 4, "failed": 1}
    assert Store(url).meta.counts["units_failed"] == 1


def test_relabel_rewrites_labels_only(tmp_path):
    url = str(tmp_path / "s")
    w, written = fill_store(url)
    key = "s0000_kinect_f0000"
    before = w.manifest()[key]
    graphs_dir = tmp_path / "s" / "units" / key / "graphs"
    snapshot = {p: (p.stat().st_mtime_ns, p.read_bytes()) for p in graphs_dir.rglob("*") if p.is_file()}
    n = before["num_graphs"]
    labels = dict(written[(0, "kinect", 0)][2])
    labels["score"] = np.full(n, -1.0, np.float32)
    labels["cls"] = np.zeros(n, np.int8)
    entry = w.write_labels(key, labels, config_hashes={"labels": "new"})
    assert entry["label_hash"] != before["label_hash"] and entry["candidate_hash"] == before["candidate_hash"]
    assert entry["class_counts"]["collision"] == n and entry["relabelled"]
    assert entry["config_hashes"] == {"graphs": "abc", "labels": "new"}
    after = {p: (p.stat().st_mtime_ns, p.read_bytes()) for p in graphs_dir.rglob("*") if p.is_file()}
    assert after == snapshot  # graph files untouched
    versions = [p for p in os.listdir(tmp_path / "s" / "units" / key / "labels") if p != "zarr.json"]
    assert versions == [entry["label_hash"]]  # the old label version is gone
    s = Store(url)
    np.testing.assert_array_equal(s.read_columns(key, ["score"])["score"], labels["score"])
    assert s.read_graphs(key).equals(written[(0, "kinect", 0)][3])
    with pytest.raises(ValueError, match="rows"):
        w.write_labels(key, {k: v[:-1] for k, v in labels.items()})
    with pytest.raises(StoreError, match="not committed"):
        w.write_labels((9, "kinect", 9), labels)


def test_lock_refusal_and_stale_recovery(tmp_path, caplog):
    url = str(tmp_path / "s")
    a = StoreWriter(url, heartbeat_s=0.05)
    a.acquire_lock()
    time.sleep(0.2)
    assert read_lock(a.fs).heartbeat > read_lock(a.fs).started  # heartbeat thread runs
    b = StoreWriter(url)
    with pytest.raises(StoreError, match=f"locked by a live writer: run {a.run_id}.*pid {os.getpid()}"):
        b.acquire_lock()
    a.release_lock()
    assert read_lock(a.fs) is None
    # a lock whose process is gone (same host) is stale and taken over with a warning
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    now = time.time()
    lock = {"host": socket.gethostname(), "pid": int(dead.stdout), "run_id": "dead", "started": now, "heartbeat": now}
    (tmp_path / "s" / "lock.json").write_text(json.dumps(lock))
    with caplog.at_level("WARNING"):
        b.acquire_lock(heartbeat=False)
    assert "stale lock" in caplog.text and read_lock(b.fs).run_id == b.run_id
    b.release_lock()
    # another host: live while the heartbeat is fresh, stale once it is old
    lock.update(host="elsewhere", pid=1, run_id="remote")
    (tmp_path / "s" / "lock.json").write_text(json.dumps(lock))
    c = StoreWriter(url, stale_after_s=60)
    with pytest.raises(StoreError, match="host elsewhere"):
        c.acquire_lock(heartbeat=False)
    lock.update(heartbeat=now - 3600)
    (tmp_path / "s" / "lock.json").write_text(json.dumps(lock))
    c.acquire_lock(heartbeat=False)
    # a worker of an older run is refused once another run holds the lock
    worker = StoreWriter(url, run_id="remote")
    with pytest.raises(StoreError, match="not by this run"):
        worker.write_unit((0, "kinect", 0), **as_unit(random_unit(np.random.default_rng(0), 3)))
    assert break_lock(c.fs, force=True).run_id == c.run_id and read_lock(c.fs) is None  # its holder is alive


def test_not_a_store_and_version_errors(tmp_path):
    with pytest.raises(StoreError, match="does not exist"):
        Store(tmp_path / "missing")
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "a.txt").write_text("x")
    with pytest.raises(StoreError, match="no gtg_meta.json"):
        Store(tmp_path / "junk")
    with pytest.raises(StoreError, match="not a gtg-data store"):
        StoreWriter(tmp_path / "junk")
    url = tmp_path / "s"
    StoreWriter(url)
    meta_path = url / "gtg_meta.json"
    meta = json.loads(meta_path.read_text())
    del meta["checksum"]  # hand edits below: a document without its checksum (as before format 2.2) is not checked
    meta["format_version"] = "3.0"
    meta_path.write_text(json.dumps(meta))
    with pytest.raises(StoreError, match="format version 3.0.*use a newer gtg-data"):
        Store(url)
    meta["format_version"] = "1.0"  # an older MAJOR: the error names the converter
    meta_path.write_text(json.dumps(meta))
    with pytest.raises(StoreError, match="format version 1.0.*gtg-data migrate"):
        Store(url)
    meta["format_version"] = "2.7"  # a newer MINOR version stays readable
    meta_path.write_text(json.dumps(meta))
    assert Store(url).meta.format_version == "2.7"
    meta["extra"] = 1  # ... and the fields a newer MINOR adds are ignored
    meta_path.write_text(json.dumps(meta))
    assert Store(url).meta.format_version == "2.7"
    meta["format_version"] = FORMAT_VERSION  # at this reader's own version an unknown field is damage
    meta_path.write_text(json.dumps(meta))
    with pytest.raises(SchemaError, match="unknown field"):
        Store(url)


def test_config_change_and_input_checks(tmp_path):
    url = tmp_path / "s"
    w, _ = fill_store(url)
    with pytest.raises(StoreError, match="config hash"):
        StoreWriter(url, pipeline_config={"graphs": {"k": 6}})
    changed = StoreWriter(url, pipeline_config={"graphs": {"k": 6}}, allow_config_change=True)
    assert Store(url).meta.pipeline_config == {"graphs": {"k": 5}}  # nothing is written before the lock
    with changed:
        pass
    assert Store(url).meta.pipeline_config == {"graphs": {"k": 6}}
    grasps, prov, labels, graphs = random_unit(np.random.default_rng(1), 5)
    with pytest.raises(ValueError, match="graphs for 4 candidates"):
        w.write_unit((5, "kinect", 0), grasps=grasps[:4], provenance=None, labels={k: v[:4] for k, v in labels.items()}, graphs=graphs)
    with pytest.raises(ValueError, match="missing"):
        w.write_unit((5, "kinect", 0), grasps=grasps, provenance=prov, labels={"score": labels["score"]}, graphs=graphs)
    with pytest.raises(ValueError, match="cannot be stored"):
        w.write_unit((5, "kinect", 0), grasps=grasps, provenance={"score": np.zeros(5)}, labels=labels, graphs=graphs)  # reserved name
    with pytest.raises(ValueError, match="cannot be stored"):
        w.write_unit((5, "kinect", 0), grasps=grasps, provenance={"note": np.array(["a"] * 5)}, labels=labels, graphs=graphs)
    with pytest.raises(ValueError, match="shape"):
        w.write_unit((5, "kinect", 0), grasps=grasps, provenance={"source": np.zeros(4)}, labels=labels, graphs=graphs)
    with pytest.raises(ValueError, match="s0000_kinect_f0000"):
        w.write_unit("bad-key", grasps=grasps, provenance=prov, labels=labels, graphs=graphs)


def test_extra_provenance_columns(tmp_path):
    url = tmp_path / "s"
    w = StoreWriter(url)
    rng = np.random.default_rng(4)
    for frame, n in ((0, 6), (1, 4)):
        grasps, prov, labels, graphs = random_unit(rng, n)
        prov = {**prov, "placement_index": np.arange(n, dtype=np.int8), "top": np.linspace(0, 1, n, dtype=np.float32)}
        w.write_unit((1, "kinect", frame), grasps=grasps, provenance=prov, labels=labels, graphs=graphs)
    s = Store(url)
    assert {"placement_index", "top"} <= set(s.column_names())
    np.testing.assert_array_equal(s.column("placement_index"), np.r_[np.arange(6), np.arange(4)].astype(np.int8))
    assert s.column("placement_index").dtype == np.int8
    assert s.manifest()["s0001_kinect_f0000"]["extra_columns"] == {"placement_index": "|i1", "top": "<f4"}
    with pytest.raises(StoreError, match="unknown column"):
        s.column("surface")


def test_writer_pickles_for_dask_tasks(tmp_path):
    url = tmp_path / "s"
    w = StoreWriter(url, run_id="run1")
    w.acquire_lock(heartbeat=False)  # a task writes for the driver's run while that run holds the lock
    w2 = pickle.loads(pickle.dumps(w))
    assert w2.url == w.url and w2.run_id == "run1"
    data = random_unit(np.random.default_rng(2), 4)
    w2.write_unit((2, "realsense", 5), **as_unit(data))
    assert Store(url).read_graphs("s0002_realsense_f0005").equals(data[3])


def test_json_schemas_match_the_code():
    meta_schema = json.loads((SCHEMAS / "store_meta.schema.json").read_text())
    entry_schema = json.loads((SCHEMAS / "manifest_entry.schema.json").read_text())
    import dataclasses

    assert set(meta_schema["required"]) == {f.name for f in dataclasses.fields(StoreMeta)} - set(OPTIONAL_META_FIELDS)
    assert set(meta_schema["properties"]) == {f.name for f in dataclasses.fields(StoreMeta)}
    assert set(entry_schema["required"]) == set(MANIFEST_FIELDS) - set(OPTIONAL_MANIFEST_FIELDS)
    assert set(entry_schema["properties"]) == set(MANIFEST_FIELDS)


def test_meta_of_an_older_minor_lacks_label_inputs_and_a_newer_minor_may_add_fields():
    import json

    from gtg_data.errors import SchemaError

    signed = json.loads(StoreMeta().to_json())
    assert StoreMeta.from_json(json.dumps(signed)).checksum == signed["checksum"]
    with pytest.raises(StoreError, match="edited or damaged"):  # 2.2: an edit no longer matches its checksum
        StoreMeta.from_json(json.dumps(signed | {"graph": {"k": 3, "max_nodes": 140}}))
    doc = {k: v for k, v in signed.items() if k != "checksum"}  # the edits below: documents without a checksum
    old = {k: v for k, v in doc.items() if k not in ("label_inputs", "files")} | {"format_version": "2.0"}
    assert StoreMeta.from_json(json.dumps(old)).label_inputs == {}
    newer = doc | {"format_version": "2.99", "a_later_field": [1]}
    assert StoreMeta.from_json(json.dumps(newer)).format_version == "2.99"
    with pytest.raises(SchemaError, match="unknown field"):
        StoreMeta.from_json(json.dumps(doc | {"a_later_field": [1]}))
