"""The unit write's direct encoder: the same files as zarr's own write, byte for byte, and a `files` record equal
to what reading the files back gives (locally and on the S3 server), after a write and after a relabel."""

from __future__ import annotations

import numpy as np
import pytest
import zarr
import zarr.storage

from gtg_data.store import Store, StoreWriter
from gtg_data.store.format.arrays import encode_arrays, write_arrays
from gtg_data.store.format.fs import StoreFS
from gtg_data.store.format.integrity import unit_checksums
from gtg_data.store.format.layout import StoreLayout, unit_path
from gtg_data.testing.graphs import as_unit, random_unit
from gtg_data.testing.s3 import s3_available

SMALL = StoreLayout(node_chunk=4, node_shard=16, graph_chunk=3, graph_shard=9)


def zarr_files(specs, layout) -> dict[str, bytes]:
    """The reference: the files zarr itself writes for the arrays (into memory)."""
    ms = zarr.storage.MemoryStore()
    write_arrays(ms, specs, layout)
    own = tuple(f"{name}/" for name, *_ in specs)
    return {k: v.to_bytes() for k, v in ms._store_dict.items() if k.startswith(own)}


@pytest.mark.parametrize("n", [0, 1, 5, 16, 17, 33, 100])
@pytest.mark.parametrize("layout", [SMALL, StoreLayout(codec="lz4", clevel=5, shuffle="bitshuffle")])
def test_encoded_files_are_zarrs_byte_for_byte(n, layout):
    rng = np.random.default_rng(n)
    specs = [("u/xyz", rng.random((n, 3)).astype(np.float32), 4, 16),
             ("u/flag", rng.random(n) < 0.5, 3, 9),
             ("u/nbr", rng.integers(0, 9, (n, 5)).astype(np.uint8), 4, 16),
             ("u/grasp", rng.random((n, 17)).astype(np.float32), 3, 9),
             ("u/ptr", np.arange(n + 1, dtype=np.int64), 3, 9),
             ("u/obj", rng.integers(-9, 9, n).astype(np.int16), 3, 9),
             ("u/big_endian", rng.random(n).astype(">f4"), 3, 9)]
    ref = zarr_files(specs, layout)
    got = encode_arrays(specs, layout)
    assert sorted(got) == sorted(ref)
    assert [k for k in ref if got[k] != ref[k]] == []
    if n > 16:  # more than one shard: the last one ends early (its chunks past the data absent, as zarr writes)
        assert "u/xyz/c/1/0" in got


def check_record(url, key):
    """The commit record's files and stored_bytes equal what the files on disk give."""
    entry = StoreWriter(url).manifest()[key]
    assert entry["files"] == unit_checksums(StoreFS(url), key)
    assert entry["stored_bytes"] == StoreFS(url).size_bytes(unit_path(key))
    return entry


def valid_unit(rng, n: int, seed: int):
    """random_unit's candidates, provenance and labels with well-formed graphs (random_csr: verify checks them)."""
    from gtg_data.graphs import CSRGraphs
    from gtg_data.testing.graphs import random_csr

    c = random_csr(n, seed, min_nodes=1)
    n_in = np.bincount(np.repeat(np.arange(n), np.diff(c.node_ptr)), weights=c.node_region == 0, minlength=n)
    graphs = CSRGraphs(node_xyz=c.node_xyz, node_region=c.node_region, nbr=c.nbr, node_ptr=c.node_ptr, n_inside=n_in)
    return (*random_unit(rng, n)[:3], graphs)


def write_and_relabel(url, layout=SMALL):
    rng = np.random.default_rng(0)
    w = StoreWriter(url, layout=layout)
    a, b = valid_unit(rng, 40, 1), valid_unit(rng, 7, 2)
    w.write_unit((0, "kinect", 0), **as_unit(a))
    w.write_unit((0, "kinect", 1), **as_unit(b))
    e0 = check_record(url, "s0000_kinect_f0000")
    assert "graphs/node_xyz/c/1/0" in e0["files"] and "labels/zarr.json" in e0["files"]  # several shards
    labels = dict(as_unit(a)["labels"])
    labels["score"] = np.where(labels["score"] > 0, labels["score"] * 0.5, labels["score"]).astype(np.float32)
    e1 = w.write_labels("s0000_kinect_f0000", labels)
    assert e1["label_hash"] != e0["label_hash"]
    check_record(url, "s0000_kinect_f0000")
    w.write_labels("s0000_kinect_f0000", labels)  # the same labels again: the same files
    assert check_record(url, "s0000_kinect_f0000")["files"] == e1["files"]
    w.finalize(show_progress=False)
    s = Store(url)
    np.testing.assert_array_equal(s.read_columns("s0000_kinect_f0000", ["score"])["score"], labels["score"])
    g = s.read_graphs("s0000_kinect_f0001", 0, 7)
    np.testing.assert_array_equal(g.node_xyz, as_unit(b)["graphs"].node_xyz)
    return s


def test_write_and_relabel_record_what_is_on_disk(tmp_path):
    from gtg_data.store.tools.verify import verify_store

    url = str(tmp_path / "store.zarr")
    write_and_relabel(url)
    report = verify_store(url, workers=1, show_progress=False)  # checksums and content hashes
    assert report.ok, (report.store_problems, report.damaged)


@pytest.mark.skipif(not s3_available(), reason="needs the s3 extra (s3fs) and moto[server]")
def test_write_on_s3_records_what_is_on_the_server_without_reading_it_back(s3, tmp_path):
    from gtg_data.testing.pipeline import store_content_hash

    bucket = s3.make_bucket()
    url = f"s3://{bucket}/store.zarr"
    w = StoreWriter(url, layout=SMALL)
    rng = np.random.default_rng(0)
    w.write_unit((0, "kinect", 0), **as_unit(random_unit(rng, 20, min_nodes=1)))
    s3.reset_counts()
    w.write_unit((0, "kinect", 1), **as_unit(random_unit(rng, 20, min_nodes=1)))
    assert s3.counts.get("GET", 0) == 0  # no file is read back for its checksum
    check_record(url, "s0000_kinect_f0001")
    write_and_relabel(str(tmp_path / "local.zarr"))
    remote = write_and_relabel(f"s3://{bucket}/other.zarr")
    assert remote.num_graphs == 47
    assert store_content_hash(f"s3://{bucket}/other.zarr") == store_content_hash(tmp_path / "local.zarr")
