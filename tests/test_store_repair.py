"""Fault injection on a store built with the pipeline: every store-wide file is covered by a checksum that
readers (sampler, loader) and `gtg-data verify --deep` check, the metadata is cross-checked against the data,
a deleted commit record is a named problem, and `gtg-data repair` + `gtg-data run` give back the store an
undamaged build gives."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from gtg_data.cli.main import main
from gtg_data.errors import StoreError
from gtg_data.pipeline import config_from_recipe_dict, run_pipeline
from gtg_data.store import open_store
from gtg_data.testing.pipeline import FAKE_STAGES, fake_recipe, make_fake_root, store_content_hash


def _cfg(root, store):
    return config_from_recipe_dict(fake_recipe(root, store))


def _fingerprint(url) -> dict:
    """What an identical store must share: arrays and columns (content hash), index, segments, stats."""
    s = open_store(url)
    index = s.index()
    return {"content": store_content_hash(url), "stats": s.stats(),
            "index": {c: index.column(c).to_pylist() for c in ("gid", "cls", "score", "mu_min", "node_start")},
            "cls": s.column("cls").tolist(), "score": s.column("score").tolist(),
            "units": [(u.key, u.num_graphs, u.row_start) for u in s.units]}


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    d = tmp_path_factory.mktemp("repair")
    root = make_fake_root(d / "root")
    store = d / "store.zarr"
    assert run_pipeline(_cfg(root, store), stages=FAKE_STAGES, show_progress=False).ok
    return root, store, _fingerprint(store)


@pytest.fixture
def store(built, tmp_path):
    dst = tmp_path / "store.zarr"
    shutil.copytree(built[1], dst)
    return dst


def _flip(path: Path, at: float = 0.4, n: int = 1) -> None:
    b = bytearray(path.read_bytes())
    i = int(len(b) * at)
    for j in range(i, i + n):
        b[j] ^= 0xA5
    path.write_bytes(bytes(b))


def _segment(store: Path) -> Path:
    return sorted((store / "columns").rglob("*.parquet"))[0]


def _part(store: Path) -> Path:
    return sorted((store / "index").rglob("*.parquet"))[0]


def _verify_names(store, capsys, name: str) -> str:
    assert main(["verify", str(store), "--deep", "--quiet"]) == 1
    out = capsys.readouterr().out
    assert name in out, out
    return out


def _rewrite_segment_values(seg: Path) -> None:
    """Valid Parquet with other values, its metadata (unit list) kept: what a careless tool would write."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    t = pq.read_table(seg)
    t = t.set_column(1, "score", pa.array(np.full(len(t), 0.99, np.float32)))
    pq.write_table(t, seg, compression="zstd")


@pytest.mark.parametrize("damage", ["flip", "rewrite"])
def test_damaged_segment_is_named_by_verify_sampler_and_loader(store, capsys, damage):
    seg = _segment(store)
    _flip(seg) if damage == "flip" else _rewrite_segment_values(seg)
    rel = seg.relative_to(store).as_posix()
    _verify_names(store, capsys, rel)
    from gtg_data.loader import RebalancedSampler

    for read in (lambda s: s.column("cls"), lambda s: RebalancedSampler.from_store(s), lambda s: s.column("score")):
        with pytest.raises(StoreError, match=rel.replace("=", ".").replace("/", ".")):
            read(open_store(store))
    assert open_store(store, verify=False).num_graphs  # the opt-out still opens


def test_damaged_index_part_is_named(store, capsys):
    part = _part(store)
    _flip(part, at=0.2, n=8)
    rel = part.relative_to(store).as_posix()
    _verify_names(store, capsys, rel)
    with pytest.raises(StoreError, match="part-"):
        open_store(store).index()


def test_edited_metadata_is_blamed_not_the_units(store, capsys):
    meta_path = store / "gtg_meta.json"
    m = json.loads(meta_path.read_text())
    m["graph"]["k"] = 3
    m["counts"]["graphs"] = 99999
    meta_path.write_text(json.dumps(m))
    out = _verify_names(store, capsys, "gtg_meta.json: graph.k is 3, the units' nbr arrays have 5")
    assert "counts" in out and "graphs/nbr" not in out and "0 damaged unit(s)" in out
    with pytest.raises(StoreError, match="gtg_meta.json.*edited or damaged"):
        open_store(store)
    # the same edits with a recomputed checksum are still caught by the cross-checks
    from gtg_data.store.format.meta import meta_checksum

    m["checksum"] = meta_checksum(m)
    m["graph"]["max_nodes"] = 10
    m["checksum"] = meta_checksum(m)
    meta_path.write_text(json.dumps(m))
    out = _verify_names(store, capsys, "graph.max_nodes is 10")
    assert "graph.k is 3" in out and "counts" in out


def test_deleted_record_is_named_and_not_committed_for_run(store, capsys):
    rec = sorted((store / "manifest").glob("*.json"))[0]
    key = rec.stem
    rec.unlink()
    out = _verify_names(store, capsys, f"manifest/{key}.json: its commit record is missing")
    assert "Traceback" not in out
    assert main(["verify", str(store), "--mark-damaged", "--quiet"]) == 1
    capsys.readouterr()
    assert key in open_store(store).failed_units  # marked: the next run rebuilds it


def test_a_run_rebuilds_a_unit_whose_record_was_deleted(built, store):
    root, _, want = built
    rec = sorted((store / "manifest").glob("*.json"))[0]
    rec.unlink()
    with pytest.raises(StoreError, match="commit record is missing"):
        open_store(store).read_graphs(rec.stem)
    summary = run_pipeline(_cfg(root, store), stages=FAKE_STAGES, show_progress=False)
    assert summary.ok and [r.key for r in summary.built] == [rec.stem]
    assert _fingerprint(store) == want


def test_truncated_manifest_is_named_by_verify(store, capsys):
    mp = store / "manifest.parquet"
    mp.write_bytes(mp.read_bytes()[:300])
    _verify_names(store, capsys, "manifest.parquet")


def test_repair_then_run_gives_the_undamaged_store(built, store, capsys):
    root, _, want = built
    # every kind of damage at once
    _flip(_segment(store))
    _flip(_part(store), at=0.2, n=8)
    parts = sorted((store / "index").rglob("*.parquet"))
    meta_path = store / "gtg_meta.json"
    m = json.loads(meta_path.read_text())
    m["graph"]["k"], m["counts"]["graphs"] = 3, 99999
    meta_path.write_text(json.dumps(m))
    records = sorted((store / "manifest").glob("*.json"))
    records[3].unlink()
    shard = sorted((store / "units" / records[5].stem / "graphs" / "node_xyz" / "c").rglob("*"))
    _flip([p for p in shard if p.is_file()][0], at=0.5, n=4)  # unit data: only a rebuild helps
    partial = store / "units" / records[6].stem / "graphs" / "zarr.0123456789abcdef0123456789abcdef.partial"
    partial.write_bytes(b"{")
    assert main(["repair", str(store)]) == 1  # one unit marked for rebuilding
    out = capsys.readouterr().out
    assert f"restored     manifest/{records[3].stem}.json" in out and f"marked       {records[5].stem}" in out
    assert "graph.k 3 -> 5" in out and not partial.exists()
    assert parts[0].relative_to(store).as_posix() in out  # its part rebuilt from the arrays
    assert main(["verify", str(store), "--deep", "--quiet"]) == 0
    capsys.readouterr()
    assert open_store(store).failed_units == [records[5].stem]
    summary = run_pipeline(_cfg(root, store), stages=FAKE_STAGES, show_progress=False)
    assert summary.ok and [r.key for r in summary.built] == [records[5].stem]
    assert _fingerprint(store) == want


def test_repair_rebuilds_a_truncated_manifest(built, store, capsys):
    mp = store / "manifest.parquet"
    mp.write_bytes(mp.read_bytes()[:300])
    assert main(["repair", str(store)]) == 0
    capsys.readouterr()
    assert _fingerprint(store) == built[2]
