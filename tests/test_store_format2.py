"""Store format 2: per-unit index parts (hive dataset), journal + incremental finalize, manifest.parquet,
partial stats, column segments, and `gtg-data migrate` of a format 1.0 store."""

from __future__ import annotations

import json
import uuid

import numpy as np
import pyarrow.parquet as pq
import pytest
from store_v1 import write_v1_store

from gtg_data.cameras import CAMERAS
from gtg_data.cli.main import main
from gtg_data.errors import StoreError
from gtg_data.store import Store, StoreWriter, open_store
from gtg_data.store.engine.index import SCORE_BIN_EDGES
from gtg_data.store.format.changes import list_changes
from gtg_data.store.format.fs import StoreFS
from gtg_data.store.format.layout import FORMAT_VERSION, index_part_path
from gtg_data.store.format.manifest import read_catalog
from gtg_data.testing.graphs import STORE_UNITS as UNITS
from gtg_data.testing.graphs import as_unit, fill_store, small_layout
from gtg_data.testing.graphs import random_unit as make_unit

SMALL = small_layout()


@pytest.fixture(params=["local", "memory"])
def url(request, tmp_path):
    return str(tmp_path / "store") if request.param == "local" else f"memory://gtg-f2-{uuid.uuid4().hex}"


def stats_from_columns(s: Store) -> dict:
    """The statistics the slow way: every graph's columns (what format 1 finalize computed)."""
    cam, cls, score = s.column("camera"), s.column("cls"), s.column("score")
    nodes, n_in = s.column("num_nodes").astype(np.int64), s.column("n_inside").astype(np.int64)

    def cc(mask):
        b = np.bincount(cls[mask].astype(np.int64), minlength=3)
        return {"collision": int(b[0]), "low_quality": int(b[1]), "feasible": int(b[2])}

    return {
        "graphs": len(cls),
        "class_counts": {"all": cc(np.ones(len(cls), bool)), **{c: cc(cam == i) for i, c in enumerate(CAMERAS)}},
        "source_counts": {"raw": int((s.column("source") == 0).sum()), "inpainted": int((s.column("source") == 1).sum())},
        "score_histogram": {c: np.histogram(score[cam == i], SCORE_BIN_EDGES)[0].tolist() for i, c in enumerate(CAMERAS)},
        "nodes": [int(nodes.sum()), int(nodes.min()), int(nodes.max()), int((nodes == 0).sum()),
                  np.bincount(nodes, minlength=141).tolist(), float(nodes.mean()), float(n_in.mean())],
    }


def comparable(stats: dict) -> dict:
    npg = stats["nodes_per_graph"]
    return {"graphs": stats["graphs"], "class_counts": stats["class_counts"], "source_counts": stats["source_counts"],
            "score_histogram": {c: stats["score_histogram"][c] for c in CAMERAS},
            "nodes": [npg["total"], npg["min"], npg["max"], npg["empty_graphs"], npg["histogram"],
                      pytest.approx(npg["mean"]), pytest.approx(npg["mean_inside"])]}


def zarr_column(s: Store, name: str) -> np.ndarray:
    return np.concatenate([s.read_columns(u.key, [name])[name] for u in s.units])


def test_parts_journal_and_incremental_finalize(url):
    w, written = fill_store(url)
    fs = StoreFS(url)
    # every commit wrote its index part and a journal marker; nothing store-wide exists yet
    assert sorted(list_changes(fs)) == sorted(f"s{u[0]:04d}_{u[1]}_f{u[2]:04d}" for u in UNITS)
    assert fs.exists(index_part_path((0, "kinect", 0))) and not fs.exists("manifest.parquet")
    s = open_store(url)  # readable before any finalize: the journal names every unit
    assert s.num_graphs == 40 + 75 + 33 + 21 and comparable(s.current_stats()) == stats_from_columns(s)
    w.finalize(show_progress=False)
    assert w.last_finalize["touched_units"] == 5 and list_changes(fs) == {}
    cat = read_catalog(fs)
    assert cat.column("key").to_pylist() == sorted(cat.column("key").to_pylist())
    s = open_store(url)
    assert comparable(s.stats()) == stats_from_columns(s)
    # a finalize with nothing touched reads no unit
    w.finalize(show_progress=False)
    assert w.last_finalize == {"touched_units": 0, "pending_units": 0, "partitions": 0, "segment_unit_reads": 0,
                               "full": False}
    # touch two units (one rewritten, one relabelled) and add one: only those three are read
    rng = np.random.default_rng(5)
    w.write_unit((0, "kinect", 0), **as_unit(make_unit(rng, 17)))
    labels = dict(written[(1, "realsense", 0)][2])
    labels["score"] = np.full(33, 0.5, np.float32)
    labels["cls"] = np.full(33, 2, np.int8)
    w.write_labels((1, "realsense", 0), labels)
    w.write_unit((2, "kinect", 4), **as_unit(make_unit(rng, 11)))
    stale = open_store(url)  # opened before the finalize: segments of touched partitions are stale
    np.testing.assert_array_equal(stale.column("cls"), zarr_column(stale, "cls"))
    w.finalize(show_progress=False)
    assert w.last_finalize["touched_units"] == 3 and w.last_finalize["segment_unit_reads"] == 3
    s = open_store(url)
    assert comparable(s.stats()) == stats_from_columns(s)
    for name in ("cls", "score", "scene", "camera", "frame"):
        np.testing.assert_array_equal(s.column(name), zarr_column(s, name))
    # the incremental result equals a full rebuild from every record
    before = read_catalog(fs).drop_columns(["record"])
    w.finalize(show_progress=False, full=True)
    assert read_catalog(fs).drop_columns(["record"]).equals(before)
    # the global index (with gid) equals the arrays
    idx = s.index()
    assert idx.column("gid").to_pylist() == list(range(s.num_graphs))
    np.testing.assert_array_equal(idx.column("score").to_numpy(), s.column("score"))
    np.testing.assert_array_equal(idx.column("num_nodes").to_numpy(), s.column("num_nodes"))


def test_open_reads_the_compacted_manifest_not_every_record(tmp_path, monkeypatch):
    url = str(tmp_path / "s")
    w, _ = fill_store(url)
    w.write_failure((9, "kinect", 0), "RuntimeError: no points")
    w.finalize(show_progress=False)
    listed, read = [], []
    real_listdir, real_read = StoreFS.listdir, StoreFS.read_bytes
    monkeypatch.setattr(StoreFS, "listdir", lambda self, rel: listed.append(rel) or real_listdir(self, rel))
    monkeypatch.setattr(StoreFS, "read_bytes", lambda self, rel: read.append(rel) or real_read(self, rel))
    s = Store(url)
    assert listed == ["changes"] and sorted(read) == ["gtg_meta.json", "manifest.parquet"]
    assert len(s.units) == 5 and s.failed_units == ["s0009_kinect_f0000"]
    assert s.manifest()["s0009_kinect_f0000"]["error"] == "RuntimeError: no points"
    # a unit committed after the finalize is visible through its journal marker (one more record read)
    w.write_unit((4, "kinect", 0), **as_unit(make_unit(np.random.default_rng(1), 6)))
    read.clear()
    s.refresh()
    assert "manifest/s0004_kinect_f0000.json" in read and s.unit("s0004_kinect_f0000").num_graphs == 6


@pytest.fixture(scope="module")
def finalized_store(tmp_path_factory):
    url = str(tmp_path_factory.mktemp("hive") / "s")
    w, _ = fill_store(url)
    w.finalize(show_progress=False)
    return url, open_store(url)


def test_index_parts_are_one_hive_dataset(finalized_store):
    _, s = finalized_store
    t = s.index_dataset().to_table()
    assert t.num_rows == s.num_graphs
    assert sorted(set(zip(t.column("camera").to_pylist(), t.column("scene").to_pylist()))) == sorted(
        {(u.camera, u.scene) for u in s.units if u.num_graphs})
    kinect0 = s.index_dataset().to_table(filter=(__import__("pyarrow.dataset").dataset.field("camera") == "kinect"))
    assert kinect0.num_rows == sum(u.num_graphs for u in s.units if u.camera == "kinect")


def test_index_reads_with_duckdb(finalized_store):
    duckdb = pytest.importorskip("duckdb")
    url, s = finalized_store
    q = (f"SELECT camera, scene, count(*) AS n FROM read_parquet('{url}/index/**/*.parquet', hive_partitioning=true)"
         " GROUP BY ALL ORDER BY scene, camera")
    got = duckdb.sql(q).fetchall()
    want = {}
    for u in s.units:
        if u.num_graphs:
            want[(u.camera, u.scene)] = want.get((u.camera, u.scene), 0) + u.num_graphs
    assert sorted((c, int(sc), n) for c, sc, n in got) == sorted((c, sc, n) for (c, sc), n in want.items())


def test_index_reads_with_polars(finalized_store):
    pl = pytest.importorskip("polars")
    url, s = finalized_store
    df = pl.scan_parquet(f"{url}/index/**/*.parquet", hive_partitioning=True).select(
        pl.col("score").sum(), pl.len()).collect()
    assert df["len"][0] == s.num_graphs
    assert df["score"][0] == pytest.approx(float(s.column("score").astype(np.float64).sum()), rel=1e-5)


def test_finalize_repairs_a_missing_part_and_keeps_units_in_flight(tmp_path):
    url = str(tmp_path / "s")
    w, written = fill_store(url)
    w.finalize(show_progress=False)
    fs = StoreFS(url)
    # a writer that died after its commit but before its index part: finalize rebuilds the part
    w.write_unit((0, "kinect", 2), **as_unit(make_unit(np.random.default_rng(3), 8)))
    fs.delete(index_part_path((0, "kinect", 2)))
    # a writer that died before its commit: its marker stays for the next finalize
    w.write_unit((5, "realsense", 0), **as_unit(make_unit(np.random.default_rng(4), 4)))
    fs.delete("manifest/s0005_realsense_f0000.json")
    w.finalize(show_progress=False)
    assert fs.exists(index_part_path((0, "kinect", 2)))
    assert w.last_finalize["pending_units"] == 1 and list(list_changes(fs)) == ["s0005_realsense_f0000"]
    s = open_store(url)
    assert "s0005_realsense_f0000" not in [u.key for u in s.units]
    np.testing.assert_array_equal(s.index().column("score").to_numpy(), s.column("score"))
    assert comparable(s.stats()) == stats_from_columns(s)


def test_finalize_folds_the_journal_in_batches(tmp_path, monkeypatch):
    """A finalize holds one batch of commit records at a time; the result does not depend on the batch."""
    import gtg_data.store.engine.finalize as fin

    results, real = {}, fin.entries_table
    for batch in (1000, 2):
        url = str(tmp_path / f"b{batch}")
        w, _ = fill_store(url)
        w.write_unit((5, "realsense", 0), **as_unit(make_unit(np.random.default_rng(4), 4)))
        StoreFS(url).delete("manifest/s0005_realsense_f0000.json")  # died before its commit: stays pending
        monkeypatch.setattr(fin, "FOLD_BATCH", batch)
        calls = []
        monkeypatch.setattr(fin, "entries_table", lambda entries, calls=calls: calls.append(len(entries)) or real(entries))
        w.finalize(show_progress=False)
        assert w.last_finalize["touched_units"] == len(UNITS) + 1 and w.last_finalize["pending_units"] == 1
        assert max(calls) <= batch and sum(calls) == len(UNITS)
        s = open_store(url)
        assert comparable(s.stats()) == stats_from_columns(s)
        results[batch] = (read_catalog(StoreFS(url)).drop_columns(["record"]), s.stats()["class_counts"])
        w.finalize(show_progress=False, full=True)  # the full rebuild batches the same way
        assert read_catalog(StoreFS(url)).drop_columns(["record"]).equals(results[batch][0])
    assert results[2][0].drop_columns(["stored_bytes"]).equals(results[1000][0].drop_columns(["stored_bytes"]))
    assert results[2][1] == results[1000][1]


def test_migrate_a_format_1_store(url, capsys):
    rng = np.random.default_rng(0)
    units = {u: make_unit(rng, n) for u, n in zip(UNITS, (40, 0, 75, 33, 21))}
    write_v1_store(url, units, SMALL, failed=[(9, "kinect", 0)])
    old_stats = json.loads(StoreFS(url).read_bytes("stats.json"))
    with pytest.raises(StoreError, match="format version 1.0.*gtg-data migrate"):
        open_store(url)
    with pytest.raises(StoreError, match="gtg-data migrate"):
        StoreWriter(url)
    assert main(["migrate", url]) == 0
    assert f"format 1.0 -> {FORMAT_VERSION}; 6 units, 6 converted" in capsys.readouterr().out
    s = open_store(url)
    assert s.meta.format_version == FORMAT_VERSION and not StoreFS(url).exists("index.parquet")
    assert len(s.units) == 5 and s.failed_units == ["s0009_kinect_f0000"]
    for u in s.units:
        grasps, prov, labels, graphs = units[(u.scene, u.camera, u.frame)]
        assert s.read_graphs(u.key).equals(graphs)
        np.testing.assert_array_equal(s.read_columns(u.key, ["score"])["score"], labels["score"])
    new_stats = s.stats()
    for k in ("units", "graphs", "class_counts", "source_counts", "score_histogram"):
        assert new_stats[k] == old_stats[k]
    a, b = new_stats["nodes_per_graph"], old_stats["nodes_per_graph"]
    assert {k: a[k] for k in ("total", "min", "max", "empty_graphs", "histogram")} == \
        {k: b[k] for k in ("total", "min", "max", "empty_graphs", "histogram")}
    assert [a[k] for k in ("mean", "mean_inside", "mean_outside")] == pytest.approx(
        [b[k] for k in ("mean", "mean_inside", "mean_outside")])
    np.testing.assert_array_equal(s.column("cls"), zarr_column(s, "cls"))
    assert main(["migrate", url]) == 0 and "nothing to do" in capsys.readouterr().out
    # the migrated store is an ordinary format 2 store: write, finalize incrementally
    w = StoreWriter(url)
    w.write_unit((7, "kinect", 0), **as_unit(make_unit(rng, 5)))
    w.finalize(show_progress=False)
    assert w.last_finalize["touched_units"] == 1 and open_store(url).num_graphs == 169 + 5
    # migrated records carry no file checksums: verify checks them by content hash, the new unit by its files
    from gtg_data.store.tools.verify import verify_store

    report = verify_store(url, show_progress=False)
    assert not report.store_problems and len(report.verdicts) == 6
    assert [v.key for v in report.verdicts if not v.legacy] == ["s0007_kinect_f0000"]
    assert [v.files_checked > 0 for v in report.verdicts] == [not v.legacy for v in report.verdicts]
    # make_unit's random neighbour lists break the CSR invariant; the hashes and files all agree
    assert {p.array for v in report.verdicts for p in v.problems} <= {"graphs/nbr"}


def test_interrupted_migration_resumes(tmp_path, monkeypatch):
    from gtg_data.store.tools import migrate as mig

    url = str(tmp_path / "s")
    rng = np.random.default_rng(1)
    write_v1_store(url, {u: make_unit(rng, 10 + i) for i, u in enumerate(UNITS)}, SMALL)
    calls = []
    real = mig._migrate_unit

    def dies_on_third(fs, entry, max_nodes):
        calls.append(entry["key"])
        if len(calls) == 3:
            raise OSError("connection reset")
        return real(fs, entry, max_nodes)

    monkeypatch.setattr(mig, "_migrate_unit", dies_on_third)
    with pytest.raises(OSError):
        mig.migrate_store(url, threads=1, show_progress=False)
    with pytest.raises(StoreError, match="gtg-data migrate"):  # still 1.0 until the switch
        open_store(url)
    monkeypatch.setattr(mig, "_migrate_unit", real)
    done = [json.loads(p.read_text())["format_version"] for p in (tmp_path / "s" / "manifest").glob("*.json")]
    assert 2 <= done.count(FORMAT_VERSION) <= 4
    r = mig.migrate_store(url, threads=1, show_progress=False)
    assert r["units"] == 5 and r["migrated"] == 5 - done.count(FORMAT_VERSION)  # units converted before are skipped
    s = open_store(url)
    assert s.num_graphs == sum(10 + i for i in range(5))
    assert pq.read_table(StoreFS(url).path("manifest.parquet")).num_rows == 5


def _catalog_chunk(keys: list[str]):
    """Manifest rows of unit keys (only the columns the merge orders by)."""
    import pyarrow as pa

    from gtg_data.store.format.layout import UnitSpec

    specs = [UnitSpec.parse(k) for k in keys]
    return pa.table({"key": keys, "scene": pa.array([s.scene for s in specs], pa.int16()),
                     "camera": [s.camera for s in specs], "frame": pa.array([s.frame for s in specs], pa.int16())})


def test_merge_sorted_interleaves_sorted_streams():
    """Two streams of chunks in canonical order, disjoint keys, any chunk sizes: one stream in canonical order,
    holding at most one chunk of each."""
    from gtg_data.store.format.layout import UnitSpec
    from gtg_data.store.format.manifest import merge_sorted

    rng = np.random.default_rng(7)
    for trial in range(30):
        units = {UnitSpec(int(rng.integers(0, 12)), CAMERAS[int(rng.integers(0, 2))], int(rng.integers(0, 40)))
                 for _ in range(int(rng.integers(0, 120)))}
        keys = [u.key for u in sorted(units)]
        side = rng.random(len(keys)) < rng.random()

        def chunks(ks, size):
            return [_catalog_chunk(ks[i:i + size]) for i in range(0, len(ks), size)]

        a = [k for k, s in zip(keys, side) if s]
        b = [k for k, s in zip(keys, side) if not s]
        size_a, size_b = int(rng.integers(1, 9)), int(rng.integers(1, 9))
        out = list(merge_sorted(iter(chunks(a, size_a)), iter(chunks(b, size_b))))
        assert [k for c in out for k in c.column("key").to_pylist()] == keys, trial
        assert all(0 < len(c) <= size_a + size_b for c in out)
    assert list(merge_sorted(iter(()), iter(()))) == []


def _store_of_many_partitions(url, seed=0):
    rng = np.random.default_rng(seed)
    w = StoreWriter(url, pipeline_config={"graphs": {"k": 5}}, source={"root": "/data", "kind": "real"}, layout=SMALL)
    units = [(sc, cam, f) for sc in (4, 0, 2) for cam in CAMERAS for f in (3, 0, 1)]
    for i, unit in enumerate(units):
        w.write_unit(unit, **as_unit(make_unit(rng, int(rng.integers(0, 9)) if i % 5 else 0)))
    w.write_failure((2, "kinect", 7), "RuntimeError: boom")
    return w, units


def test_finalize_streams_the_manifest_in_row_groups(tmp_path, monkeypatch):
    """With tiny chunks, finalize merges manifest.parquet chunk by chunk (many row groups, no chunk beyond one
    per stream) and gives the same catalogue, stats and segments as in one piece; incremental == full."""
    import gtg_data.store.engine.finalize as fin
    import gtg_data.store.format.manifest as man

    results = {}
    for batch in (1000, 2):
        url = str(tmp_path / f"b{batch}")
        monkeypatch.setattr(fin, "FOLD_BATCH", batch)
        monkeypatch.setattr(man, "CATALOG_BATCH", batch)
        sizes, real = [], man.merge_sorted

        def spy(*streams, sizes=sizes, real=real):
            for chunk in real(*streams):
                sizes.append(len(chunk))
                yield chunk

        monkeypatch.setattr(fin, "merge_sorted", spy)
        w, units = _store_of_many_partitions(url)
        w.finalize(show_progress=False)
        rng = np.random.default_rng(9)  # touch three units in three partitions, one of them emptied
        for unit, n in (((0, "realsense", 1), 6), ((4, "kinect", 0), 0), ((2, "realsense", 3), 8)):
            w.write_unit(unit, **as_unit(make_unit(rng, n)))
        w.write_unit((5, "kinect", 0), **as_unit(make_unit(rng, 5)))  # a new partition
        w.finalize(show_progress=False)
        assert w.last_finalize["touched_units"] == 4 and w.last_finalize["partitions"] == 4
        fs = StoreFS(url)
        meta = pq.ParquetFile(fs.path("manifest.parquet")).metadata
        assert meta.num_rows == len(units) + 2
        if batch == 2:
            assert meta.num_row_groups > 5 and max(sizes) <= 4
        s = open_store(url)
        assert comparable(s.stats()) == stats_from_columns(s) and s.current_stats() == s.stats()
        for name in ("cls", "score"):
            np.testing.assert_array_equal(s.column(name), zarr_column(s, name))
        assert [u.row_start for u in s.units] == list(np.cumsum([0] + [u.num_graphs for u in s.units])[:-1])
        cat = read_catalog(fs).drop_columns(["record", "stored_bytes"])
        w.finalize(show_progress=False, full=True)
        assert read_catalog(fs).drop_columns(["record", "stored_bytes"]).equals(cat)
        results[batch] = (cat, s.stats())
    assert results[2][0].equals(results[1000][0]) and results[2][1] == results[1000][1]


def test_a_failed_finalize_leaves_the_manifest_and_the_journal(url, monkeypatch):
    """An error while the new manifest.parquet is being written keeps the old one whole (no partial file,
    no temporary left) and the journal markers, so the next finalize does the work."""
    import gtg_data.store.format.manifest as man

    w, _ = fill_store(url)
    w.finalize(show_progress=False)
    fs = StoreFS(url)
    before = fs.read_bytes("manifest.parquet")
    w.write_unit((7, "kinect", 0), **as_unit(make_unit(np.random.default_rng(1), 6)))
    real = man.CatalogWriter.write

    def failing(self, chunk):
        real(self, chunk)
        raise OSError("disk full")

    monkeypatch.setattr(man.CatalogWriter, "write", failing)
    with pytest.raises(OSError, match="disk full"):
        w.finalize(show_progress=False)
    assert fs.read_bytes("manifest.parquet") == before
    assert not [n for n in fs.listdir("") if ".tmp-" in n]
    assert list(list_changes(fs)) == ["s0007_kinect_f0000"]
    monkeypatch.setattr(man.CatalogWriter, "write", real)
    w.finalize(show_progress=False)
    s = open_store(url)
    assert "s0007_kinect_f0000" in [u.key for u in s.units] and comparable(s.stats()) == stats_from_columns(s)


def test_a_damaged_manifest_parquet_is_named_and_rebuilt_from_the_records(url):
    """manifest.parquet is derived: a damaged one is a SchemaError naming it (finalize changes nothing), and
    finalize(full=True) rebuilds it from the per-unit records alone."""
    from gtg_data.errors import SchemaError

    w, _ = fill_store(url)
    w.finalize(show_progress=False)
    s = open_store(url)
    want = (comparable(s.stats()), [(u.key, u.row_start) for u in s.units])
    fs = StoreFS(url)
    fs.write_bytes("manifest.parquet", b"PAR1 not really")
    with pytest.raises(SchemaError, match="manifest.parquet"):
        open_store(url)
    w.write_unit((7, "kinect", 0), **as_unit(make_unit(np.random.default_rng(1), 6)))
    with pytest.raises(SchemaError, match="manifest.parquet"):
        w.finalize(show_progress=False)
    assert fs.read_bytes("manifest.parquet") == b"PAR1 not really" and "s0007_kinect_f0000" in list_changes(fs)
    fs.delete("manifest/s0007_kinect_f0000.json")  # and the new unit dies before its commit: pending
    w.finalize(show_progress=False, full=True)
    s = open_store(url)
    assert (comparable(s.stats()), [(u.key, u.row_start) for u in s.units]) == want
    for name in ("cls", "score"):
        np.testing.assert_array_equal(s.column(name), zarr_column(s, name))
