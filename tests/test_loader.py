"""Rebalanced sampler and streaming loader: class counts, redraws, determinism, resume, sharding, memory."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import torch

from gtg_data.label_classes import CLASS_COLLISION, CLASS_FEASIBLE, CLASS_LOW_QUALITY
from gtg_data.loader import GraphStream, InMemoryStore, LoaderConfig, RebalancedSampler, densify
from gtg_data.testing.graphs import random_csr, random_store, torch_single_thread


@pytest.fixture(autouse=True)
def _one_thread():
    with torch_single_thread():
        yield

def _cfg(**kw):
    base = dict(num_collision=300, num_low_quality=200, batch_size=50, block_graphs=128, shuffle_buffer=512)
    base.update(kw)
    return LoaderConfig(**base)


def test_epoch_set_class_counts_and_redraw_every_R():
    store = random_store(4000, seed=1)
    cls = store.column("cls")
    s = RebalancedSampler.from_store(store, config=_cfg(resample_every=3), seed=7)
    sets = [s.epoch_set(e) for e in range(7)]
    for ids in sets:
        c = cls[ids]
        assert (c == CLASS_FEASIBLE).sum() == (cls == CLASS_FEASIBLE).sum()  # all feasible graphs
        assert (c == CLASS_COLLISION).sum() == 300
        assert (c == CLASS_LOW_QUALITY).sum() == 200
        assert len(np.unique(ids)) == len(ids)
    assert np.array_equal(sets[0], sets[1]) and np.array_equal(sets[1], sets[2])
    assert not np.array_equal(sets[2], sets[3])  # redrawn at epoch 3
    assert np.array_equal(sets[3], sets[5]) and not np.array_equal(sets[5], sets[6])


def test_fewer_than_asked_warns_and_takes_all():
    store = random_store(1000, seed=2)
    cls = store.column("cls")
    n_low = int((cls == CLASS_LOW_QUALITY).sum())
    s = RebalancedSampler.from_store(store, config=_cfg(num_low_quality=10_000), seed=0)
    with pytest.warns(UserWarning, match="low-quality"):
        ids = s.epoch_set(0)
    assert (cls[ids] == CLASS_LOW_QUALITY).sum() == n_low


def test_no_feasible_and_empty_scene_filter_are_errors():
    store = random_store(500, seed=3, feasible=0.0)
    with pytest.raises(ValueError, match="no feasible"):
        RebalancedSampler.from_store(store, config=_cfg())
    store = random_store(500, seed=3)
    with pytest.raises(ValueError, match=r"scene filter \[99\] matches no graph"):
        RebalancedSampler.from_store(store, config=_cfg(), scenes=[99])


def test_scene_filter_restricts_ids():
    store = random_store(2000, seed=4)
    s = RebalancedSampler.from_store(store, config=_cfg(num_collision=50, num_low_quality=50), scenes=[1, 2])
    ids = s.epoch_set(0)
    assert set(np.unique(store.column("scene")[ids])) <= {1, 2}


def test_order_is_pure_function_of_seed_and_epoch():
    store = random_store(3000, seed=5)
    a = RebalancedSampler.from_store(store, config=_cfg(), seed=11)
    b = RebalancedSampler.from_store(store, config=_cfg(), seed=11)
    c = RebalancedSampler.from_store(store, config=_cfg(), seed=12)
    assert np.array_equal(a.order(4), b.order(4))
    assert not np.array_equal(a.order(4), a.order(5))  # same set (round 0), new order
    assert np.array_equal(np.sort(a.order(4)), np.sort(a.order(5)))
    assert not np.array_equal(a.order(4), c.order(4))


def test_windows_are_bounded_and_chunk_aligned():
    store = random_store(3000, seed=6, chunk_graphs=64)
    cfg = _cfg(block_graphs=200, shuffle_buffer=400)  # 200 rounds down to 3 chunks = 192 rows
    plan = RebalancedSampler.from_store(store, config=cfg).plan(0)
    sizes = plan.block_stops - plan.block_starts
    assert sizes.max() <= 192
    unit_starts = {u.row_start for u in store.units}
    assert all(((a - max(s for s in unit_starts if s <= a)) % 64) == 0 for a in plan.block_starts)
    for blocks, ids in zip(plan.window_blocks, plan.window_ids):
        assert sizes[blocks].sum() <= 2 * cfg.shuffle_buffer
        blk = np.searchsorted(plan.block_starts, ids, side="right") - 1
        assert set(blk) <= set(blocks)


def _collect(stream):
    out = {"ids": [], "y": [], "x": [], "mask": [], "nbr": []}
    for b in stream:
        for k in out:
            out[k].append(b[k])
    return {k: torch.cat(v) for k, v in out.items()}


@pytest.mark.parametrize("cache", [True, False])
def test_stream_delivers_epoch_set_once_with_correct_content(cache):
    store = random_store(2500, seed=7)
    stream = GraphStream(store, config=_cfg(round_cache=cache), seed=3)
    stream.set_epoch(2)
    got = _collect(stream)
    ids = got["ids"].numpy()
    assert np.array_equal(ids, stream.epoch_order(2))
    if not cache:
        assert np.array_equal(ids, stream.sampler.order(2))
    assert np.array_equal(np.sort(ids), stream.sampler.epoch_set(2))
    assert torch.equal(got["y"], torch.from_numpy(store.column("score")[ids]))
    ref = densify(store.read_rows(0, store.num_graphs), max_nodes=140)
    assert torch.equal(got["x"], torch.from_numpy(ref["x"][ids]))
    assert torch.equal(got["mask"], torch.from_numpy(ref["mask"][ids]))
    assert torch.equal(got["nbr"], torch.from_numpy(ref["nbr"][ids]))


@pytest.mark.parametrize("cache", [True, False])
def test_resume_mid_epoch_is_exact(cache):
    store = random_store(2500, seed=8)
    full = GraphStream(store, config=_cfg(round_cache=cache), seed=5)
    full.set_epoch(1)
    ref = [b["ids"] for b in full]
    s1 = GraphStream(store, config=_cfg(round_cache=cache), seed=5)
    s1.set_epoch(1)
    it = iter(s1)
    first = [next(it)["ids"] for _ in range(7)]
    state = s1.state_dict()
    s2 = GraphStream(store, config=_cfg(round_cache=cache), seed=999)  # seed comes from the state
    s2.load_state_dict(state)
    rest = [b["ids"] for b in s2]
    assert torch.equal(torch.cat(first + rest), torch.cat(ref))


def test_load_state_from_other_store_is_refused():
    s = GraphStream(random_store(1200, seed=9), config=_cfg())
    other = GraphStream(random_store(1300, seed=9), config=_cfg())
    with pytest.raises(ValueError, match="1200 graphs"):
        other.load_state_dict(s.state_dict())


@pytest.mark.parametrize("cache", [True, False])
def test_rank_splits_are_disjoint_and_complete(cache):
    store = random_store(3000, seed=10)
    cfg = _cfg(shuffle_buffer=256, round_cache=cache)
    parts = []
    for r in range(3):
        st = GraphStream(store, config=cfg, seed=1, rank=r, world_size=3)
        st.set_epoch(0)
        parts.append(np.concatenate([b["ids"].numpy() for b in st]))
    allids = np.concatenate(parts)
    assert len(allids) == len(np.unique(allids))
    assert np.array_equal(np.sort(allids), RebalancedSampler.from_store(store, config=cfg, seed=1).epoch_set(0))
    assert all(len(p) > 0 for p in parts)


@pytest.mark.parametrize("cache", [True, False])
def test_dataloader_two_workers_yields_each_id_once(cache):
    store = random_store(2000, seed=11)
    cfg = _cfg(shuffle_buffer=256, round_cache=cache)
    stream = GraphStream(store, config=cfg, seed=2)
    stream.set_epoch(3)
    dl = torch.utils.data.DataLoader(stream, batch_size=None, num_workers=2)
    ids = torch.cat([b["ids"] for b in dl]).numpy()
    assert len(ids) == len(np.unique(ids))
    assert np.array_equal(np.sort(ids), stream.sampler.epoch_set(3))


class GuardedStore(InMemoryStore):
    """Refuses node-data reads of more than `limit` graphs at once, and counts rows read."""

    def __init__(self, *a, limit: int, **kw):
        super().__init__(*a, **kw)
        self.limit, self.rows_read, self.max_read = limit, 0, 0

    def read_rows(self, start, stop):
        if stop - start > self.limit:
            raise AssertionError(f"read of {stop - start} graphs exceeds the block limit {self.limit}")
        self.rows_read += stop - start
        self.max_read = max(self.max_read, stop - start)
        return super().read_rows(start, stop)

    def read_graphs(self, *a):  # the loader must go through read_rows in blocks
        raise AssertionError("unexpected read_graphs")


@pytest.mark.parametrize("cache", [True, False])
def test_stream_memory_is_bounded_to_blocks(cache, tmp_path):
    base = random_store(4000, seed=12, chunk_graphs=32)
    store = GuardedStore(base._csr, {k: base.column(k) for k in ("score", "scene", "frame")}, chunk_graphs=32,
                         limit=128)
    cfg = _cfg(block_graphs=128, shuffle_buffer=256, round_cache=cache, cache_dir=str(tmp_path), resample_every=2)
    st = GraphStream(store, config=cfg, seed=0)
    st.set_epoch(0)
    n = sum(len(b["ids"]) for b in st)
    assert n == len(st.sampler.epoch_set(0))
    assert store.max_read <= 128
    assert store.rows_read <= store.num_graphs  # every block read at most once per epoch
    first = store.rows_read
    st.set_epoch(1)  # same round: the cache serves it without touching the store
    assert sum(len(b["ids"]) for b in st) == n
    assert store.rows_read == (first if cache else 2 * first)
    st.set_epoch(2)  # new round: read again, the old round's cache files are replaced
    list(st)
    assert store.rows_read > (first if cache else 2 * first)
    if cache:
        assert len(list(st._cache_root.iterdir())) == 1
        root = st._cache_root
        del st
        import gc

        gc.collect()
        assert not root.exists()  # the cache folder goes with the stream


def test_inside_only_drops_outside_nodes_and_rebuilds_knn():
    csr = random_csr(20, seed=13)
    d = densify(csr, max_nodes=140, inside_only=True, k=5)
    n_in = np.bincount(np.repeat(np.arange(20), np.diff(csr.node_ptr)), weights=csr.node_region == 0, minlength=20)
    assert np.array_equal(d["mask"].sum(1), n_in.astype(int))
    assert (d["x"][d["mask"]][:, 3] == 1).all()
    g = 0
    n = int(n_in[g])
    p = d["x"][g, :n, :3]
    dist = ((p[:, None] - p[None]) ** 2).sum(-1)
    np.fill_diagonal(dist, np.inf)
    assert np.array_equal(np.sort(d["nbr"][g, :n], 1), np.sort(np.argsort(dist, 1, kind="stable")[:, :5], 1))


def _scatter_dense(csr, max_nodes):
    """Plain per-graph reference of densify: pad every graph into its own rows."""
    b, k = csr.num_graphs, csr.k
    x = np.zeros((b, max_nodes, 5), np.float32)
    nbr = np.tile(np.arange(max_nodes)[None, :, None], (b, 1, k))
    mask = np.zeros((b, max_nodes), bool)
    for i in range(b):
        g = csr.graph(i)
        x[i, :g.num_nodes] = g.features()
        nbr[i, :g.num_nodes] = g.nbr
        mask[i, :g.num_nodes] = True
    return {"x": x, "nbr": nbr, "mask": mask}


def test_densify_matches_per_graph_scatter():
    csr = random_csr(30, seed=14)
    ref = _scatter_dense(csr, 140)
    for part in (csr, csr.slice(7, 19), csr.take([5, 2, 29])):
        mine, want = densify(part, max_nodes=140), _scatter_dense(part, 140)
        for k in ("x", "nbr", "mask"):
            assert np.array_equal(want[k], mine[k]), k
    assert np.array_equal(densify(csr.slice(7, 19), max_nodes=140)["x"], ref["x"][7:19])


def test_csr_take_slice_concat_roundtrip():
    csr = random_csr(10, seed=15)
    sub = csr.take(np.array([3, 1]))
    a, b = csr.node_ptr[3], csr.node_ptr[4]
    assert np.array_equal(sub.node_xyz[: b - a], csr.node_xyz[a:b])
    view = csr.slice(2, 6)
    assert view.node_xyz.base is not None and view.equals(csr.take(np.arange(2, 6)))
    assert type(csr).concat([csr.slice(0, 4), csr.slice(4, 10)]).equals(csr)
    n_in = np.bincount(np.repeat(np.arange(10), np.diff(csr.node_ptr)), weights=csr.node_region == 0, minlength=10)
    assert np.array_equal(csr.n_inside, n_in)  # derived from the regions when not given


def test_to_pyg_batch_matches_graph_structure():
    pytest.importorskip("torch_geometric")
    from gtg_data.loader import to_pyg_batch

    store = random_store(300, seed=16)
    st = GraphStream(store, config=_cfg(batch_size=8, num_collision=20, num_low_quality=20), seed=0)
    batch = next(iter(st))
    pb = to_pyg_batch(batch)
    assert pb.num_graphs == 8
    assert pb.x.shape[0] == int(batch["mask"].sum())
    assert pb.edge_index.shape[1] == pb.x.shape[0] * 5
    # each edge stays within one graph
    assert torch.equal(pb.batch[pb.edge_index[0]], pb.batch[pb.edge_index[1]])


def test_config_validation():
    with pytest.raises(ValueError, match="batch_size"):
        LoaderConfig(batch_size=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        LoaderConfig()
