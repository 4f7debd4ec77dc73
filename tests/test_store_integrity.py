"""Fault injection on a freshly written store: damage is a one-line StoreError naming unit, array and file,
never fill values or silently altered data; `gtg-data verify` finds it and --mark-damaged makes the next run
rebuild exactly the damaged units."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import zarr

from gtg_data.cli.main import main
from gtg_data.errors import StoreError
from gtg_data.graphs import CSRGraphs
from gtg_data.grasp import GraspArray
from gtg_data.store import StoreLayout, StoreWriter, open_store
from gtg_data.store.format.layout import index_part_path
from gtg_data.store.tools.verify import csr_problems, mark_damaged, verify_store
from gtg_data.testing.graphs import as_unit

LAYOUT = StoreLayout(node_chunk=256, node_shard=1024, graph_chunk=16, graph_shard=64)
UNITS = [(0, "kinect", 0), (0, "realsense", 0), (1, "kinect", 0)]


def good_unit(rng, n):
    """Well-formed candidates, labels and graphs (neighbours inside their graph, inside nodes first)."""
    sizes = rng.integers(0, 60, n)
    n_in = np.minimum(sizes, rng.integers(0, 30, n))
    ptr = np.concatenate([[0], np.cumsum(sizes)])
    m = int(ptr[-1])
    local = np.arange(m) - np.repeat(ptr[:-1], sizes)
    region = (local >= np.repeat(n_in, sizes)).astype(np.uint8)
    nbr = (rng.random((m, 5)) * np.repeat(np.maximum(sizes, 1), sizes)[:, None]).astype(np.uint8)
    graphs = CSRGraphs(node_xyz=rng.normal(size=(m, 3)).astype(np.float32), node_region=region, nbr=nbr, node_ptr=ptr, n_inside=n_in)
    score = rng.choice([-1.0, -0.5, 0.3, 0.8], n).astype(np.float32)
    cls = np.where(score < -0.75, 0, np.where(score < -0.25, 1, 2))
    labels = {"score": score, "cls": cls, "mu_min": rng.uniform(0.1, 1, n), "object_id": rng.integers(0, 88, n),
              "collision": score == -1, "empty": np.zeros(n, bool), "part": np.full(n, -1)}
    return GraspArray(rng.normal(size=(n, 17)).astype(np.float32)), None, labels, graphs


@pytest.fixture(scope="module")
def pristine_store(tmp_path_factory):
    url = str(tmp_path_factory.mktemp("integrity") / "store.zarr")
    rng = np.random.default_rng(7)
    w = StoreWriter(url, pipeline_config={"x": 1}, source={"root": "", "kind": "synthetic"}, layout=LAYOUT)
    with w:
        for unit, n in zip(UNITS, (90, 40, 70)):
            w.write_unit(unit, **as_unit(good_unit(rng, n)), config_hashes={"candidate": "c", "label": "l"})
        w.finalize(show_progress=False)
    return url


@pytest.fixture
def store_url(pristine_store, tmp_path):
    """A fresh copy of the module's store for each test to damage."""
    url = str(tmp_path / "store.zarr")
    shutil.copytree(pristine_store, url)
    return url


def touch(url, key):
    """Journal marker for a hand-edited commit record, so readers overlay it on manifest.parquet."""
    from gtg_data.store.format.changes import mark_changed
    from gtg_data.store.format.fs import StoreFS

    mark_changed(StoreFS(url), key)


def shard(url, key, array):
    files = sorted(p for p in (Path(url) / "units" / key / array / "c").rglob("*") if p.is_file())
    return files[0]


def first_error(url, fn, verify=True):
    with pytest.raises(StoreError) as err:
        fn(open_store(url, verify=verify))
    msg = str(err.value)
    assert "\n" not in msg
    return msg


def test_clean_store_verifies(store_url, capsys):
    report = verify_store(store_url, workers=2, show_progress=False)
    assert report.ok and len(report.verdicts) == 3
    assert report.bytes_checked > 0 and report.mb_per_s > 0
    assert all(v.files_checked > 20 and not v.legacy for v in report.verdicts)
    assert main(["verify", store_url]) == 0
    out = capsys.readouterr().out
    assert out.count("ok       s0") == 3 and "MB/s" in out


def test_deleted_node_shard_is_an_error_not_zeros(store_url, capsys):
    key = "s0000_kinect_f0000"
    shard(store_url, key, "graphs/node_xyz").unlink()
    for verify in (True, False):
        msg = first_error(store_url, lambda s: s.read_graphs(key), verify)
        assert key in msg and "graphs/node_xyz" in msg and "missing" in msg
    assert main(["verify", store_url]) == 1
    out = capsys.readouterr().out
    assert f"DAMAGED  {key}" in out and "array graphs/node_xyz" in out and f"units/{key}/graphs/node_xyz/c/" in out
    assert "1 damaged unit" in out


def test_deleted_score_shard_is_an_error_not_fill(store_url):
    key = "s0000_realsense_f0000"
    s = open_store(store_url)
    label_hash = s.unit(key).label_hash
    shard(store_url, key, f"labels/{label_hash}/score").unlink()
    msg = first_error(store_url, lambda s: s.read_columns(key, ["score"]), verify=False)  # column("score") reads columns/
    assert key in msg and "labels/score" in msg


@pytest.mark.parametrize("flips", [1, 64])
def test_flipped_bytes_in_a_shard(store_url, flips):
    key = "s0001_kinect_f0000"
    f = shard(store_url, key, "graphs/node_xyz")
    raw = bytearray(f.read_bytes())
    rng = np.random.default_rng(flips)
    for pos in rng.choice(np.arange(16, len(raw) // 2), flips, replace=False):  # chunk data, not the index
        raw[pos] ^= 0x5A
    f.write_bytes(bytes(raw))
    msg = first_error(store_url, lambda s: s.read_graphs(key))
    assert key in msg and "checksum" in msg and "node_xyz" in msg
    report = verify_store(store_url, show_progress=False)
    assert [v.key for v in report.damaged] == [key]
    assert report.damaged[0].problems[0].array == "graphs/node_xyz"


def test_empty_shard_and_corrupt_metadata_are_one_line_errors(store_url):
    key = "s0000_kinect_f0000"
    shard(store_url, key, "graphs/nbr").write_bytes(b"")
    msg = first_error(store_url, lambda s: s.read_graphs(key), verify=False)
    assert key in msg and "graphs/nbr" in msg and "bytes" in msg
    doc = Path(store_url) / "units" / key / "candidates" / "grasp" / "zarr.json"
    doc.write_text("{not json")
    msg = first_error(store_url, lambda s: s.read_columns(key, ["grasp"]), verify=False)
    assert f"units/{key}/candidates/grasp/zarr.json" in msg  # names the damaged file


def test_corrupt_node_ptr_names_unit_and_file(store_url):
    key = "s0000_kinect_f0000"
    arr = zarr.open_array(store=zarr.storage.LocalStore(store_url), path=f"units/{key}/graphs/node_ptr", mode="r+")
    ptr = arr[:]
    ptr[5] = -7
    arr[:] = ptr  # a decodable but wrong node_ptr (as a buggy writer or a bit flip before compression would leave)
    msg = first_error(store_url, lambda s: s.read_graphs(key), verify=False)
    assert key in msg and "node_ptr" in msg
    assert "manifest" in first_error(store_url, lambda s: s.read_graphs(key))  # size or crc32c differs
    assert not verify_store(store_url, show_progress=False).ok


def test_legacy_unit_without_file_checksums_is_checked_by_content_hash(store_url):
    key = "s0000_realsense_f0000"
    entry_path = Path(store_url) / "manifest" / f"{key}.json"
    entry = json.loads(entry_path.read_text())
    entry.pop("files")  # as migrated from a 1.x store (no checksums)
    entry_path.write_text(json.dumps(entry))
    touch(store_url, key)
    assert verify_store(store_url, show_progress=False).ok
    arr = zarr.open_array(store=zarr.storage.LocalStore(store_url), path=f"units/{key}/candidates/grasp", mode="r+")
    g = arr[:]
    g[3, 13] += 0.01
    arr[:] = g
    report = verify_store(store_url, show_progress=False)
    assert [v.key for v in report.damaged] == [key] and report.damaged[0].legacy
    assert "candidate_hash" in report.damaged[0].problems[0].what


def test_stale_index_and_stats_are_store_problems(store_url, capsys):
    s = open_store(store_url)
    key = "s0001_kinect_f0000"
    part = index_part_path(key)
    (Path(store_url) / part).unlink()  # the unit's index part is lost
    stats_path = Path(store_url) / "stats.json"
    stats = json.loads(stats_path.read_text())
    stats["graphs"] += 1  # and stats.json no longer agrees with the commit records
    stats_path.write_text(json.dumps(stats))
    report = verify_store(store_url, show_progress=False)
    files = sorted({p.file for p in report.store_problems})  # stats.json: its checksum and its counts
    assert files == [part, "stats.json"] and s.num_graphs == 200 and report.ok is False
    assert main(["verify", store_url, "--quiet"]) == 1
    assert "DAMAGED  store: " in capsys.readouterr().out
    # a sampled verify checks the index parts of its sample only (stats.json always)
    other = next(u.key for u in s.units if u.key != key)
    assert {p.file for p in verify_store(store_url, units=[other], show_progress=False).store_problems} == {"stats.json"}
    assert sorted({p.file for p in verify_store(store_url, units=[key], show_progress=False).store_problems}) == \
        [part, "stats.json"]


def test_csr_invariants():
    rng = np.random.default_rng(1)
    g = good_unit(rng, 30)[3]
    arrays = {"node_ptr": g.node_ptr, "n_inside": g.n_inside, "node_region": g.node_region, "nbr": g.nbr.copy()}
    assert csr_problems("u", arrays, 5) == []
    big = int(np.argmax(np.diff(g.node_ptr) > 0))
    arrays["nbr"][g.node_ptr[big], 0] = 200  # outside its graph
    assert [p.array for p in csr_problems("u", arrays, 5)] == ["graphs/nbr"]
    arrays = {**arrays, "nbr": g.nbr, "node_region": 1 - g.node_region}
    assert [p.array for p in csr_problems("u", arrays, 5)] == ["graphs/node_region"]


def test_mark_damaged_makes_the_next_run_rebuild_exactly_those(store_url, capsys):
    from gtg_data.pipeline import sink
    from gtg_data.pipeline.runner import plan_units
    from gtg_data.pipeline.units import Unit

    key = "s0000_realsense_f0000"
    shard(store_url, key, "candidates/grasp").unlink()
    assert main(["verify", store_url, "--mark-damaged"]) == 1
    assert "marked 1 unit(s)" in capsys.readouterr().out
    s = open_store(store_url)
    assert key not in {u.key for u in s.units} and s.manifest()[key]["status"] == "failed"
    assert "damaged (gtg-data verify)" in s.manifest()[key]["error"]
    plan = plan_units([Unit(*u) for u in UNITS], sink.entries(StoreWriter(store_url)), candidate_config_hash="c",
                      label_config_hash="l")
    assert [u.key for u in plan.build] == [key] and not plan.relabel
    assert mark_damaged(store_url, verify_store(store_url, show_progress=False)) == []


def test_loader_verifies_on_first_read_with_opt_out(store_url):
    from gtg_data.loader import GraphStream, LoaderConfig

    key = "s0000_kinect_f0000"
    f = shard(store_url, key, "graphs/node_xyz")
    raw = bytearray(f.read_bytes())
    raw[40] ^= 0x01
    f.write_bytes(bytes(raw))
    cfg = LoaderConfig(batch_size=32, num_collision=1000, num_low_quality=1000, block_graphs=16)
    with pytest.raises(StoreError, match="checksum"):
        list(GraphStream(open_store(store_url), config=cfg))
    off = GraphStream(open_store(store_url), config=LoaderConfig(**{**cfg.__dict__, "verify_checksums": False}))
    assert not off.store.verify


def test_deep_recomputes_content_hashes_of_checksummed_units(store_url):
    from gtg_data.store.format.fs import StoreFS
    from gtg_data.store.format.integrity import unit_checksums

    key = "s0001_kinect_f0000"
    arr = zarr.open_array(store=zarr.storage.LocalStore(store_url), path=f"units/{key}/candidates/grasp", mode="r+")
    g = arr[:]
    g[0, 1] += 0.5
    arr[:] = g
    entry_path = Path(store_url) / "manifest" / f"{key}.json"
    entry = json.loads(entry_path.read_text())
    entry["files"] = unit_checksums(StoreFS(store_url), key)  # files consistent with the altered data
    entry_path.write_text(json.dumps(entry))
    touch(store_url, key)
    assert verify_store(store_url, show_progress=False).ok
    deep = verify_store(store_url, show_progress=False, deep=True)
    assert [v.key for v in deep.damaged] == [key] and deep.damaged[0].problems[0].array == "graphs+candidates"
