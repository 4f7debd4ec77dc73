"""Seeded random CSR graphs and in-memory stores shared by the loader/model/train tests (no tests here)."""

from __future__ import annotations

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
