"""The loader's compiled batch path equals its NumPy references: densify and batches (the cache's graph gather:
test_loader_cache_build.py)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from gtg_data.graphs.csr import CSRGraphs, dense_rows, densify, densify_reference
from gtg_data.loader import GraphStream, LoaderConfig
from gtg_data.testing.graphs import random_csr, random_store


def _equal(a, b):
    assert a.keys() == b.keys()
    for k in a:
        assert a[k].dtype == b[k].dtype and a[k].shape == b[k].shape, k
        assert np.array_equal(a[k], b[k]), k


@pytest.mark.parametrize("inside_only", [False, True])
def test_densify_equals_numpy_densify(inside_only):
    csr = random_csr(40, seed=3, min_nodes=1, max_nodes=140)
    for part in (csr, csr.slice(5, 17), csr.take([9, 0, 39, 9]), CSRGraphs.empty()):
        for n in (140, 150):
            _equal(densify(part, max_nodes=n, inside_only=inside_only, k=5), densify_reference(part, max_nodes=n, inside_only=inside_only,
                                                                                      k=5))
    with pytest.raises(ValueError, match="max_nodes"):
        densify(csr, max_nodes=100)


def test_densify_reads_memory_maps(tmp_path):
    csr = random_csr(12, seed=4)
    arrays = {}
    for name in ("node_xyz", "node_region", "nbr"):
        a = getattr(csr, name)
        a.tofile(tmp_path / name)
        arrays[name] = np.memmap(tmp_path / name, dtype=a.dtype, mode="r", shape=a.shape)
    mm = CSRGraphs(node_xyz=arrays["node_xyz"], node_region=arrays["node_region"], nbr=arrays["nbr"], node_ptr=csr.node_ptr)
    _equal(densify(mm, max_nodes=140), densify_reference(csr, max_nodes=140))


def test_dense_rows_gathers_any_graphs():
    csr = random_csr(30, seed=5)
    rows = np.array([7, 3, 3, 29, 0])
    first = csr.node_ptr[rows]
    got = dense_rows(csr.node_xyz, csr.node_region, csr.nbr, first, csr.node_ptr[rows + 1] - first, max_nodes=140, k=5)
    _equal(got, densify_reference(csr.take(rows), max_nodes=140))
    with pytest.raises(ValueError, match="k=4"):
        dense_rows(csr.node_xyz, csr.node_region, csr.nbr, first, csr.node_ptr[rows + 1] - first, max_nodes=140, k=4)


@pytest.mark.parametrize("drop_last", [False, True])
def test_cached_batches_equal_reference_batches(drop_last):
    """Batches gathered from the round cache == densify_reference of the same graphs, in the epoch order."""
    torch.set_num_threads(1)
    store = random_store(2300, seed=9)
    cfg = LoaderConfig(num_collision=700, num_low_quality=600, batch_size=97, block_graphs=256, shuffle_buffer=512,
                       drop_last=drop_last)
    stream = GraphStream(store, config=cfg, seed=2)
    stream.set_epoch(1)
    order = stream.epoch_order(1)
    full = store.read_rows(0, store.num_graphs)
    batches = list(stream)
    n_full = len(order) // 97
    assert len(batches) == n_full + (0 if drop_last or len(order) % 97 == 0 else 1)
    for i, b in enumerate(batches):
        ids = order[i * 97:(i + 1) * 97]
        want = densify_reference(full.take(ids), max_nodes=140)
        for k in ("x", "nbr", "mask"):
            assert torch.equal(b[k], torch.from_numpy(want[k])), k
        assert torch.equal(b["ids"], torch.from_numpy(ids))
