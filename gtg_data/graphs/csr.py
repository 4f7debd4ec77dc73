"""CSRGraphs: many ragged candidate graphs in one set of concatenated arrays (same layout in memory and on disk)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

REGION_INSIDE = 0
REGION_OUTSIDE = 1


def ragged_arange(starts: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """Concatenation of arange(s, s + c) for every (s, c), without a Python loop."""
    starts = np.asarray(starts, np.int64)
    counts = np.asarray(counts, np.int64)
    total = int(counts.sum())
    if total == 0:
        return np.zeros(0, np.int64)
    offsets = np.cumsum(counts) - counts  # position of each run in the output
    out = np.arange(total, dtype=np.int64) - np.repeat(offsets - starts, counts)
    return out


@dataclass
class GraphView:
    """One graph of a CSRGraphs: its nodes, regions, local neighbour indices and inside count."""

    xyz: np.ndarray  # (n, 3) float32 gripper frame
    region: np.ndarray  # (n,) uint8, 0 inside / 1 outside
    nbr: np.ndarray  # (n, k) uint8 local indices
    n_inside: int

    @property
    def num_nodes(self) -> int:
        return len(self.xyz)

    def features(self) -> np.ndarray:
        """(n, 5) node features (x, y, z, inside, outside) as in the paper."""
        return node_features(self.xyz, self.region)


def node_features(xyz: np.ndarray, region: np.ndarray) -> np.ndarray:
    """(M, 5) float32 features: position and the one-hot region [1,0] inside, [0,1] outside."""
    x = np.empty((len(xyz), 5), np.float32)
    x[:, :3] = xyz
    x[:, 3] = region == REGION_INSIDE
    x[:, 4] = region == REGION_OUTSIDE
    return x


@dataclass
class CSRGraphs:
    """N graphs in CSR form: node arrays concatenated, graph i owns nodes node_ptr[i]:node_ptr[i+1].

    Within a graph the inside nodes come first (FPS order), then the outside nodes (FPS order);
    n_inside[i] says where the split is. nbr holds indices local to the graph (0..n-1).
    """

    node_xyz: np.ndarray  # (M, 3) float32, gripper frame
    node_region: np.ndarray  # (M,) uint8, 0 inside / 1 outside
    nbr: np.ndarray  # (M, k) uint8, local neighbour indices
    node_ptr: np.ndarray  # (N + 1,) int64
    n_inside: np.ndarray  # (N,) int16

    def __post_init__(self):
        self.node_xyz = np.ascontiguousarray(self.node_xyz, np.float32).reshape(-1, 3)
        self.node_region = np.ascontiguousarray(self.node_region, np.uint8).reshape(-1)
        nbr = np.asarray(self.nbr)
        if nbr.ndim != 2:
            raise ValueError(f"CSRGraphs.nbr must be (M, k), got shape {nbr.shape}")
        self.nbr = np.ascontiguousarray(nbr, np.uint8)
        self.node_ptr = np.ascontiguousarray(self.node_ptr, np.int64).reshape(-1)
        self.n_inside = np.ascontiguousarray(self.n_inside, np.int16).reshape(-1)
        m = len(self.node_xyz)
        if len(self.node_ptr) < 1 or self.node_ptr[0] != 0 or self.node_ptr[-1] != m:
            raise ValueError(f"CSRGraphs.node_ptr must start at 0 and end at M={m}")
        if len(self.node_region) != m or len(self.nbr) != m:
            raise ValueError(
                f"CSRGraphs node arrays disagree in length: xyz {m}, region {len(self.node_region)}, nbr {len(self.nbr)}"
            )
        if len(self.n_inside) != self.num_graphs:
            raise ValueError(f"CSRGraphs.n_inside has {len(self.n_inside)} rows for {self.num_graphs} graphs")

    @classmethod
    def empty(cls, k: int = 5) -> CSRGraphs:
        return cls(np.zeros((0, 3), np.float32), np.zeros(0, np.uint8), np.zeros((0, k), np.uint8),
                   np.zeros(1, np.int64), np.zeros(0, np.int16))

    @property
    def num_graphs(self) -> int:
        return len(self.node_ptr) - 1

    @property
    def num_nodes(self) -> np.ndarray:
        """(N,) nodes per graph."""
        return np.diff(self.node_ptr)

    @property
    def k(self) -> int:
        return self.nbr.shape[1]

    def __len__(self) -> int:
        return self.num_graphs

    def graph(self, i: int) -> GraphView:
        """The i-th graph as plain arrays (views)."""
        if not -self.num_graphs <= i < self.num_graphs:
            raise IndexError(f"graph {i} out of range for {self.num_graphs} graphs")
        i = i % self.num_graphs
        a, b = self.node_ptr[i], self.node_ptr[i + 1]
        return GraphView(self.node_xyz[a:b], self.node_region[a:b], self.nbr[a:b], int(self.n_inside[i]))

    def take(self, idx) -> CSRGraphs:
        """The graphs at idx (int array, slice or bool mask), in that order."""
        idx = np.atleast_1d(np.arange(self.num_graphs, dtype=np.int64)[idx])
        counts = self.num_nodes[idx]
        nodes = ragged_arange(self.node_ptr[idx], counts)
        ptr = np.zeros(len(idx) + 1, np.int64)
        np.cumsum(counts, out=ptr[1:])
        return CSRGraphs(self.node_xyz[nodes], self.node_region[nodes], self.nbr[nodes], ptr, self.n_inside[idx])

    @classmethod
    def concat(cls, parts: Sequence[CSRGraphs]) -> CSRGraphs:
        """All graphs of parts, in order, as one CSRGraphs."""
        parts = list(parts)
        if not parts:
            return cls.empty()
        ks = {p.k for p in parts}
        if len(ks) != 1:
            raise ValueError(f"cannot concat CSRGraphs with different k: {sorted(ks)}")
        counts = np.concatenate([p.num_nodes for p in parts])
        ptr = np.zeros(len(counts) + 1, np.int64)
        np.cumsum(counts, out=ptr[1:])
        return cls(
            np.concatenate([p.node_xyz for p in parts]),
            np.concatenate([p.node_region for p in parts]),
            np.concatenate([p.nbr for p in parts]),
            ptr,
            np.concatenate([p.n_inside for p in parts]),
        )

    def features(self) -> np.ndarray:
        """(M, 5) node features of all graphs."""
        return node_features(self.node_xyz, self.node_region)

    def graph_of_node(self) -> np.ndarray:
        """(M,) graph index of every node."""
        return np.repeat(np.arange(self.num_graphs, dtype=np.int64), self.num_nodes)

    def equals(self, other: CSRGraphs) -> bool:
        """Exact equality of every array."""
        return all(
            np.array_equal(getattr(self, f), getattr(other, f))
            for f in ("node_xyz", "node_region", "nbr", "node_ptr", "n_inside")
        )


def csr_to_dense(csr: CSRGraphs, max_nodes: int = 140) -> dict[str, np.ndarray]:
    """Padded batch of csr: x (B, max_nodes, 5) float32, nbr (B, max_nodes, k) int64, mask (B, max_nodes) bool.

    Padding rows have zero features, neighbours pointing to themselves and mask False, so they are
    inert under max aggregation once masked.
    """
    b = csr.num_graphs
    counts = csr.num_nodes
    if b and counts.max() > max_nodes:
        worst = int(np.argmax(counts))
        raise ValueError(f"graph {worst} has {counts[worst]} nodes > max_nodes={max_nodes}")
    k = csr.k
    g = csr.graph_of_node()
    local = np.arange(len(g), dtype=np.int64) - csr.node_ptr[g]
    x = np.zeros((b, max_nodes, 5), np.float32)
    x[g, local] = csr.features()
    nbr = np.broadcast_to(np.arange(max_nodes, dtype=np.int64)[None, :, None], (b, max_nodes, k)).copy()
    nbr[g, local] = csr.nbr
    mask = np.zeros((b, max_nodes), bool)
    mask[g, local] = True
    return {"x": x, "nbr": nbr, "mask": mask}
