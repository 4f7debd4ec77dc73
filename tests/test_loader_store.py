"""The streaming loader on the real zarr Store (gtg_data.store): same batches as the in-memory reference."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from gtg_data.loader import GraphStream, InMemoryStore, LoaderConfig, densify
from gtg_data.store import StoreLayout
from gtg_data.testing.graphs import torch_single_thread, write_random_store


@pytest.fixture(autouse=True)
def _one_thread():
    with torch_single_thread():
        yield


@pytest.fixture(scope="module")
def zstore(tmp_path_factory):
    layout = StoreLayout(graph_chunk=128, graph_shard=512, node_chunk=8192, node_shard=65536)
    return write_random_store(tmp_path_factory.mktemp("zs") / "s.zarr", units=3, per_unit=400, layout=layout)


def test_stream_on_zarr_store_matches_in_memory(zstore):
    cfg = LoaderConfig(num_collision=200, num_low_quality=150, batch_size=64, block_graphs=256, shuffle_buffer=512)
    st = GraphStream(zstore, config=cfg, seed=4, scenes=[0, 2])
    st.set_epoch(1)
    batches = list(st)
    ids = torch.cat([b["ids"] for b in batches]).numpy()
    assert np.array_equal(np.sort(ids), st.sampler.epoch_set(1))
    assert set(np.unique(zstore.column("scene")[ids])) <= {0, 2}
    full = zstore.read_rows(0, zstore.num_graphs)
    ref = densify(full, max_nodes=140)
    x = torch.cat([b["x"] for b in batches]).numpy()
    assert np.array_equal(x, ref["x"][ids])
    assert np.array_equal(torch.cat([b["y"] for b in batches]).numpy(), zstore.column("score")[ids])
    # the in-memory store over the same arrays yields the same stream
    mem = InMemoryStore(full, {k: zstore.column(k) for k in ("score", "scene", "frame", "camera")},
                        chunk_graphs=zstore.chunk_graphs)
    st2 = GraphStream(mem, config=cfg, seed=4, scenes=[0, 2])
    st2.set_epoch(1)
    assert np.array_equal(torch.cat([b["ids"] for b in st2]).numpy(), ids)


def test_blocks_respect_store_chunks(zstore):
    st = GraphStream(zstore, config=LoaderConfig(block_graphs=300), seed=0)
    s = st.sampler
    assert ((s.block_stops - s.block_starts) <= 256).all()  # 300 rounds down to two 128-graph chunks
    starts = {u.row_start for u in zstore.units}
    assert all(any((a - r) % 128 == 0 and a >= r for r in starts) for a in s.block_starts)


def test_dataloader_workers_on_zarr_store(zstore):
    cfg = LoaderConfig(num_collision=200, num_low_quality=150, batch_size=64, block_graphs=128, shuffle_buffer=256)
    st = GraphStream(zstore, config=cfg, seed=1)
    st.set_epoch(0)
    dl = torch.utils.data.DataLoader(st, batch_size=None, num_workers=2)
    ids = torch.cat([b["ids"] for b in dl]).numpy()
    assert len(ids) == len(np.unique(ids))
    assert np.array_equal(np.sort(ids), st.sampler.epoch_set(0))


def test_zarr_and_memory_stores_are_graph_sources(zstore):
    from gtg_data.graphs import CSRGraphs
    from gtg_data.graphs.source import GraphSource, UnitRecord

    mem = InMemoryStore(zstore.read_rows(0, zstore.num_graphs),
                        {k: zstore.column(k) for k in ("score", "scene", "frame", "camera")},
                        chunk_graphs=zstore.chunk_graphs)
    for src in (zstore, mem):
        assert isinstance(src, GraphSource)
        assert all(isinstance(u, UnitRecord) for u in src.units)
        assert src.meta.graph["k"] == 5 and isinstance(src.url, str)
        part = src.read_rows(10, 30)
        assert isinstance(part, CSRGraphs) and part.num_graphs == 20
    assert mem.read_rows(0, mem.num_graphs).equals(zstore.read_rows(0, zstore.num_graphs))
    assert [(u.row_start, u.num_graphs) for u in mem.units] == [(u.row_start, u.num_graphs) for u in zstore.units]
    assert not isinstance(object(), GraphSource)
