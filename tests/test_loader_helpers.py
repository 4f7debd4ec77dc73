"""Seeded random CSR graphs and in-memory stores shared by the loader/model/train tests (no tests here)."""

from __future__ import annotations

import contextlib

import numpy as np

from gtg_data.loader import CSRBlock, InMemoryStore


def random_csr(n_graphs: int, seed: int = 0, min_nodes: int = 6, max_nodes: int = 140, k: int = 5) -> CSRBlock:
    """Random graphs: inside nodes first, then outside; neighbours are random other nodes of the same graph."""
    rng = np.random.default_rng(seed)
    counts = rng.integers(min_nodes, max_nodes + 1, n_graphs)
    ptr = np.zeros(n_graphs + 1, np.int64)
    np.cumsum(counts, out=ptr[1:])
    m = int(ptr[-1])
    gid = np.repeat(np.arange(n_graphs), counts)
    local = np.arange(m) - ptr[gid]
    n_in = (counts * rng.uniform(0.2, 0.8, n_graphs)).astype(np.int64)
    region = (local >= n_in[gid]).astype(np.uint8)
    nbr = ((local[:, None] + rng.integers(1, 1 << 20, (m, k))) % counts[gid][:, None]).astype(np.uint8)
    xyz = rng.normal(0, 0.03, (m, 3)).astype(np.float32)
    return CSRBlock(xyz, region, nbr, ptr)


def random_store(n_graphs: int = 3000, seed: int = 0, n_scenes: int = 6, frames_per_scene: int = 2,
                 chunk_graphs: int = 64, feasible: float = 0.1, low: float = 0.3, **kw) -> InMemoryStore:
    """An InMemoryStore with classes drawn at the given fractions and contiguous (scene, frame) units."""
    rng = np.random.default_rng(seed + 1)
    csr = random_csr(n_graphs, seed, **kw)
    u = rng.random(n_graphs)
    score = np.where(u < feasible, rng.uniform(0, 1, n_graphs), np.where(u < feasible + low, -0.5, -1.0))
    unit = np.sort(rng.integers(0, n_scenes * frames_per_scene, n_graphs))
    return InMemoryStore(csr, {"score": score.astype(np.float32), "scene": (unit // frames_per_scene).astype(np.int32),
                               "frame": (unit % frames_per_scene).astype(np.int32)}, chunk_graphs=chunk_graphs)


@contextlib.contextmanager
def torch_single_thread():
    """One intra-op thread: on a small, shared CI machine torch's thread pool only adds contention."""
    import torch

    n = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(n)


def write_zarr_store(path, units: int = 3, per_unit: int = 400, seed: int = 0, layout=None):
    """A real gtg_data.store zarr store of random graphs (scenes 0..units-1, kinect frame 0), opened for reading."""
    from gtg_data.graphs import CSRGraphs
    from gtg_data.store import StoreWriter, open_store

    rng = np.random.default_rng(seed)
    w = StoreWriter(str(path), layout=layout, source={"root": "", "kind": "synthetic"})
    eye = np.zeros((per_unit, 17), np.float32)
    eye[:, 4], eye[:, 8], eye[:, 12] = 1, 1, 1  # identity rotations
    for s in range(units):
        c = random_csr(per_unit, seed + s, min_nodes=10, max_nodes=140)
        n_in = np.bincount(np.repeat(np.arange(per_unit), np.diff(c.node_ptr)), weights=c.node_region == 0,
                           minlength=per_unit)
        g = CSRGraphs(c.node_xyz, c.node_region, c.nbr, c.node_ptr, n_in)
        u = rng.random(per_unit)
        score = np.where(u < 0.2, rng.uniform(0, 1, per_unit), np.where(u < 0.5, -0.5, -1.0)).astype(np.float32)
        from gtg_data.label_classes import class_of_score

        labels = {"score": score, "cls": class_of_score(score), "mu_min": np.full(per_unit, np.inf, np.float32),
                  "object_id": np.zeros(per_unit, np.int32), "collision": score == -1.0,
                  "empty": np.zeros(per_unit, bool), "part": np.full(per_unit, -1, np.int8)}
        w.write_unit((s, "kinect", 0), eye, None, labels, g)
    return open_store(str(path))
