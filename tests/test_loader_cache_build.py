"""The round-cache build with parallel readers: the same cache and the same batches as the serial build,
reads each block once, names a damaged chunk, drops a build its epoch abandons; its gather kernel equals
the NumPy reference."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
import torch

from gtg_data.errors import StoreError
from gtg_data.loader import GraphStream, LoaderConfig
from gtg_data.loader.kernels import gather_into_kernel, gather_into_reference
from gtg_data.store import StoreLayout, open_store
from gtg_data.testing.graphs import random_csr, random_store, torch_single_thread, write_random_store

CFG = dict(num_collision=300, num_low_quality=200, batch_size=48, block_graphs=128, shuffle_buffer=384)
LAYOUT = StoreLayout(graph_chunk=64, graph_shard=256, node_chunk=1024, node_shard=8192)


@pytest.fixture(autouse=True)
def _one_thread():
    with torch_single_thread():
        yield


@pytest.fixture(scope="module")
def zpath(tmp_path_factory):
    path = tmp_path_factory.mktemp("build") / "s.zarr"
    write_random_store(path, units=3, per_unit=500, layout=LAYOUT)
    return path


def _epochs(store, epochs=(0, 1), **kw):
    """Every batch of the given epochs of a fresh stream (seed 7)."""
    st = GraphStream(store, config=LoaderConfig(**{**CFG, **kw}), seed=7)
    out = []
    for e in epochs:
        st.set_epoch(e)
        out.append(list(st))
    return st, out


def _same(a, b):
    assert len(a) == len(b)
    for ea, eb in zip(a, b):
        assert len(ea) == len(eb)
        for ba, bb in zip(ea, eb):
            assert ba.keys() == bb.keys()
            for k in ba:
                assert torch.equal(ba[k], bb[k]), k


def test_gather_into_kernel_equals_reference():
    csr = random_csr(60, seed=11, min_nodes=0, max_nodes=140)
    for sel in ([], [5], [59, 0, 7, 7, 30], list(range(60))):
        sel = np.asarray(sel, np.int64)
        n = int((csr.node_ptr[sel + 1] - csr.node_ptr[sel]).sum())
        outs = [[np.full((n + 3, 3), -1, np.float32), np.full(n + 3, 9, np.uint8), np.full((n + 3, 5), 9, np.uint8)]
                for _ in range(2)]
        args = (csr.node_xyz, csr.node_region, csr.nbr, csr.node_ptr, sel)
        assert gather_into_kernel(*args, *outs[0]) == gather_into_reference(*args, *outs[1]) == n
        for a, b in zip(*outs):
            assert np.array_equal(a, b)
        ref = csr.take(sel)
        assert np.array_equal(outs[0][0][:n], ref.node_xyz) and np.array_equal(outs[0][2][:n], ref.nbr)


@pytest.mark.parametrize("threads", [1, 3])
def test_parallel_build_gives_the_serial_batches_and_cache(zpath, threads):
    serial_stream, serial = _epochs(open_store(zpath), prefetch=False)
    st, par = _epochs(open_store(zpath), read_threads=threads)
    _same(par, serial)
    a, b = serial_stream._cache.csr, st._cache.csr
    assert a.equals(b) and np.array_equal(serial_stream._cache.ids, st._cache.ids)
    # and the batches are those of the round cache off (the sampler's plan streamed straight from the store)
    _, direct = _epochs(open_store(zpath), epochs=(0,), round_cache=False)
    got = torch.cat([b["ids"] for b in par[0]]).numpy()
    assert np.array_equal(np.sort(got), np.sort(torch.cat([b["ids"] for b in direct[0]]).numpy()))


def test_parallel_build_on_an_in_memory_store():
    store = random_store(2500, seed=3, chunk_graphs=32)
    _, serial = _epochs(store, prefetch=False)
    _, par = _epochs(store, read_threads=4)
    _same(par, serial)


def test_each_store_block_is_read_once(zpath, monkeypatch):
    store = open_store(zpath)
    reads = []
    real = store.read_rows
    monkeypatch.setattr(store, "read_rows", lambda a, b: reads.append((a, b)) or real(a, b))
    st, _ = _epochs(store, read_threads=3)
    assert len(reads) == len(set(reads)) == len(np.unique(np.searchsorted(
        st.sampler.block_starts, st._shard_ids(0), side="right")))


def test_an_epoch_left_early_drops_its_partial_cache(zpath):
    cfg = LoaderConfig(**CFG, read_threads=2)
    st = GraphStream(open_store(zpath), config=cfg, seed=7)
    st.set_epoch(0)
    it = iter(st)
    next(it)
    it.close()  # the consumer stops after one batch: the build is abandoned, its files removed
    assert st._cache is None and list(st._cache_root.iterdir()) == []
    st.set_epoch(0)
    _, serial = _epochs(open_store(zpath), epochs=(0,), prefetch=False)
    _same([list(st)], serial)


def test_a_damaged_chunk_is_named_by_the_parallel_build(zpath, tmp_path):
    path = tmp_path / "s.zarr"
    shutil.copytree(zpath, path)
    key = "s0001_kinect_f0000"
    shard = path / "units" / key / "graphs" / "nbr" / "c" / "0" / "0"
    raw = bytearray(shard.read_bytes())
    raw[30] ^= 0x21  # inside the first chunk's data, not the shard index
    shard.write_bytes(bytes(raw))
    st = GraphStream(open_store(path), config=LoaderConfig(**CFG, read_threads=3), seed=7)
    st.set_epoch(0)
    with pytest.raises(StoreError) as err:
        list(st)
    msg = str(err.value)
    assert key in msg and "graphs/nbr" in msg and "checksum" in msg and "\n" not in msg
    assert list(st._cache_root.iterdir()) == []  # no cache (complete or partial) left behind


def test_read_threads_is_validated():
    with pytest.raises(ValueError, match="read_threads"):
        LoaderConfig(read_threads=-1)

