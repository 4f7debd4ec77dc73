"""The store's direct shard reader (the loader's fast read path) returns exactly what zarr returns."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from gtg_data.errors import StoreError
from gtg_data.store import open_store
from gtg_data.store.engine.shards import ShardSliceReader
from gtg_data.testing.graphs import fill_store


@pytest.fixture
def store(tmp_path):
    fill_store(str(tmp_path / "store"))[0].finalize(show_progress=False)
    return open_store(str(tmp_path / "store"))


def _paths(store):
    for u in store.units:
        for name in ("node_xyz", "node_region", "nbr", "node_ptr", "n_inside"):
            yield f"units/{u.key}/graphs/{name}"
        for name in ("grasp", "score", "cls", "mu_min", "collision", "source", "object_width", "sample_index"):
            yield store._column_path(u, name)


def test_direct_reads_equal_zarr(store):
    rng = np.random.default_rng(0)
    n_direct = 0
    for path in _paths(store):
        ref = store._array(path)[...]
        n_direct += store._direct.setdefault(path, ShardSliceReader.for_path(store.fs.root, path)) is not None
        n = len(ref)
        bounds = [(None, None), (0, n), (-3, None), (5, 2), (0, n + 50), (-n - 9, 7)]
        bounds += [tuple(sorted(rng.integers(0, n + 1, 2).tolist())) for _ in range(6)]
        for a, b in bounds:
            got = store._rows(path, a, b)
            want = ref[slice(a, b)]
            assert got.dtype == want.dtype and got.shape == want.shape, (path, a, b)
            np.testing.assert_array_equal(got, want, err_msg=f"{path}[{a}:{b}]")
    assert n_direct > 0  # the fast path was really taken (local store, the writer's layout)


def test_read_rows_across_units_equals_per_unit_reads(store):
    n = store.num_graphs
    whole = store.read_rows(0, n)
    parts = [store.read_graphs(u.key) for u in store.units if u.num_graphs]
    np.testing.assert_array_equal(whole.node_xyz, np.concatenate([p.node_xyz for p in parts]))
    np.testing.assert_array_equal(whole.nbr, np.concatenate([p.nbr for p in parts]))
    np.testing.assert_array_equal(whole.n_inside, np.concatenate([p.n_inside for p in parts]))
    assert whole.node_ptr[-1] == len(whole.node_xyz)


def test_unknown_layout_falls_back_to_zarr(store, tmp_path):
    u = next(u for u in store.units if u.num_graphs)
    path = f"units/{u.key}/graphs/node_xyz"
    meta = json.loads((Path(store.fs.root) / path / "zarr.json").read_text())
    meta["codecs"][0]["configuration"]["index_location"] = "start"
    assert ShardSliceReader.from_metadata(meta, store.fs.root, path) is None
    assert ShardSliceReader.for_path(store.fs.root, "units/no_such_array") is None


def _first_node_xyz_shard(store):
    """(unit, path of the first shard file) of the node_xyz array of the store's first non-empty unit."""
    u = next(u for u in store.units if u.num_graphs)
    shard = next((Path(store.fs.root) / f"units/{u.key}/graphs/node_xyz" / "c").rglob("*"))
    while shard.is_dir():
        shard = next(shard.iterdir())
    return u, shard


def test_damaged_shard_index_is_an_error(store):
    u, shard = _first_node_xyz_shard(store)
    raw = bytearray(shard.read_bytes())
    raw[-5] ^= 0xFF  # flip a byte of the shard index: the crc32c no longer matches
    shard.write_bytes(bytes(raw))
    with pytest.raises(StoreError, match="checksum"):
        store.read_graphs(u.key)


def test_c_blosc_route_equals_numcodecs(store, monkeypatch):
    from gtg_data.store.engine import shards

    assert shards._c_blosc() is not None  # numcodecs' wheels export c-blosc: the route is really tested
    paths = list(_paths(store))
    fast = {p: store._rows(p, None, None) for p in paths}
    monkeypatch.setattr(shards, "_c_blosc", lambda: None)
    slow = open_store(store.url)
    for p in paths:
        want = slow._rows(p, None, None)
        assert fast[p].dtype == want.dtype and np.array_equal(fast[p], want), p


def test_damaged_chunk_header_is_an_error_without_checksums(store):
    u, shard = _first_node_xyz_shard(store)
    raw = bytearray(shard.read_bytes())
    raw[4:8] = (10**9).to_bytes(4, "little")  # the first chunk's Blosc header promises 1 GB
    shard.write_bytes(bytes(raw))
    with pytest.raises(StoreError, match="does not decode") as err:
        open_store(store.url, verify=False).read_graphs(u.key)
    assert u.key in str(err.value) and "node_xyz" in str(err.value)
