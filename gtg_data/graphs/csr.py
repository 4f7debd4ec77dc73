"""CSRGraphs: many ragged candidate graphs in one set of concatenated arrays (same layout in memory and on disk).

The one graph-batch type of the project: the graph builder returns it, the store reads and writes it, the
loader selects, concatenates and densifies it. Its operations are vectorised row gathers (np.take), no
per-graph Python loop.
"""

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
    return np.arange(total, dtype=np.int64) - np.repeat(offsets - starts, counts)


@dataclass(frozen=True, kw_only=True)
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


class CSRGraphs:
    """N graphs in CSR form: node arrays concatenated, graph i owns nodes node_ptr[i]:node_ptr[i+1].

    Within a graph the inside nodes come first (FPS order), then the outside nodes (FPS order);
    n_inside[i] says where the split is (derived from the regions when not given). nbr holds indices
    local to the graph (0..n-1). Arrays may be memory maps or views; they are not copied when their
    dtype already fits.
    """

    __slots__ = ("node_xyz", "node_region", "nbr", "node_ptr", "_n_inside")

    def __init__(self, *, node_xyz, node_region, nbr, node_ptr, n_inside=None):
        self.node_xyz = np.asarray(node_xyz, np.float32).reshape(-1, 3)
        self.node_region = np.asarray(node_region, np.uint8).reshape(-1)
        nbr = np.asarray(nbr)
        if nbr.ndim != 2:
            raise ValueError(f"CSRGraphs.nbr must be (M, k), got shape {nbr.shape}")
        self.nbr = nbr.astype(np.uint8, copy=False)
        self.node_ptr = np.asarray(node_ptr, np.int64).reshape(-1)
        m = len(self.node_xyz)
        if len(self.node_ptr) < 1 or self.node_ptr[0] != 0 or self.node_ptr[-1] != m:
            raise ValueError(f"CSRGraphs.node_ptr must start at 0 and end at M={m}")
        if len(self.node_region) != m or len(self.nbr) != m:
            raise ValueError(
                f"CSRGraphs node arrays disagree in length: xyz {m}, region {len(self.node_region)}, nbr {len(self.nbr)}"
            )
        self._n_inside = None
        if n_inside is not None:
            n_inside = np.asarray(n_inside, np.int16).reshape(-1)
            if len(n_inside) != self.num_graphs:
                raise ValueError(f"CSRGraphs.n_inside has {len(n_inside)} rows for {self.num_graphs} graphs")
            self._n_inside = n_inside

    def __repr__(self) -> str:
        return f"CSRGraphs({self.num_graphs} graphs, {len(self.node_xyz)} nodes, k={self.k})"

    @property
    def n_inside(self) -> np.ndarray:
        """(N,) int16 inside nodes per graph (counted from the regions on first use when not given)."""
        if self._n_inside is None:
            inside = self.node_region == REGION_INSIDE
            self._n_inside = np.bincount(self.graph_of_node()[inside], minlength=self.num_graphs).astype(np.int16)
        return self._n_inside

    @classmethod
    def empty(cls, k: int = 5) -> CSRGraphs:
        return cls(node_xyz=np.zeros((0, 3), np.float32), node_region=np.zeros(0, np.uint8),
                   nbr=np.zeros((0, k), np.uint8), node_ptr=np.zeros(1, np.int64), n_inside=np.zeros(0, np.int16))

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
        return GraphView(xyz=self.node_xyz[a:b], region=self.node_region[a:b], nbr=self.nbr[a:b], n_inside=int(self.n_inside[i]))

    def take(self, idx) -> CSRGraphs:
        """The graphs at idx (int array, slice or bool mask), in that order, as a compact copy."""
        if isinstance(idx, slice) or np.asarray(idx).dtype == bool:
            idx = np.arange(self.num_graphs, dtype=np.int64)[idx]
        idx = np.atleast_1d(np.asarray(idx, np.int64))
        if len(idx) and (idx.min() < -self.num_graphs or idx.max() >= self.num_graphs):
            raise IndexError(f"graph index out of range for {self.num_graphs} graphs")
        idx = idx % max(self.num_graphs, 1)
        starts = self.node_ptr[idx]
        counts = self.node_ptr[idx + 1] - starts
        nodes = ragged_arange(starts, counts)
        ptr = np.zeros(len(idx) + 1, np.int64)
        np.cumsum(counts, out=ptr[1:])
        n_in = None if self._n_inside is None else self._n_inside[idx]
        # np.take: ~3x faster than fancy indexing for these row gathers, same result
        return CSRGraphs(node_xyz=self.node_xyz.take(nodes, axis=0), node_region=self.node_region.take(nodes, axis=0),
                         nbr=self.nbr.take(nodes, axis=0), node_ptr=ptr, n_inside=n_in)

    def slice(self, start: int, stop: int) -> CSRGraphs:
        """Graphs [start, stop) as views of the node arrays (no node copy)."""
        start, stop = max(0, int(start)), min(self.num_graphs, int(stop))
        stop = max(start, stop)
        a, b = int(self.node_ptr[start]), int(self.node_ptr[stop])
        n_in = None if self._n_inside is None else self._n_inside[start:stop]
        return CSRGraphs(node_xyz=self.node_xyz[a:b], node_region=self.node_region[a:b], nbr=self.nbr[a:b], node_ptr=self.node_ptr[start:stop + 1] - a,
                         n_inside=n_in)

    @classmethod
    def concat(cls, parts: Sequence[CSRGraphs]) -> CSRGraphs:
        """All graphs of parts, in order, as one CSRGraphs."""
        parts = list(parts)
        if not parts:
            return cls.empty()
        if len(parts) == 1:
            return parts[0]
        ks = {p.k for p in parts}
        if len(ks) != 1:
            raise ValueError(f"cannot concat CSRGraphs with different k: {sorted(ks)}")
        counts = np.concatenate([p.num_nodes for p in parts])
        ptr = np.zeros(len(counts) + 1, np.int64)
        np.cumsum(counts, out=ptr[1:])
        n_in = None
        if all(p._n_inside is not None for p in parts):
            n_in = np.concatenate([p._n_inside for p in parts])
        return cls(node_xyz=np.concatenate([p.node_xyz for p in parts]),
                   node_region=np.concatenate([p.node_region for p in parts]),
                   nbr=np.concatenate([p.nbr for p in parts]), node_ptr=ptr, n_inside=n_in)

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


def _knn_real(xyz: np.ndarray, counts: np.ndarray, k: int) -> np.ndarray:
    """kNN among the first counts[i] slots of each dense graph, with the graph builder's semantics (B, N, k)."""
    from gtg_data.graphs.sampling import knn_padded

    return np.asarray(knn_padded(xyz, counts.astype(np.int64), k), dtype=np.int64)


def densify(csr: CSRGraphs, *, max_nodes: int = 140, inside_only: bool = False, k: int | None = None) -> dict[str, np.ndarray]:
    """Padded batch of csr: x (B,N,5) float32 [x,y,z,inside,outside], nbr (B,N,k) int64, mask (B,N) bool.

    Padding slots have zero features, neighbours pointing to themselves and mask False, so they are inert
    under max aggregation once masked; real nodes only ever point at real nodes. With `inside_only`, outside
    nodes are dropped and the kNN graph is rebuilt among the inside nodes (the ablation's "inside points
    only" input). One compiled pass writes the batch (graphs/kernels.py; densify_reference is the NumPy
    form it equals).
    """
    if inside_only:
        keep = np.flatnonzero(csr.node_region == REGION_INSIDE)
        b = csr.num_graphs
        counts = np.bincount(csr.graph_of_node()[keep], minlength=b).astype(np.int64)
        first = np.zeros(b, np.int64)
        np.cumsum(counts[:-1], out=first[1:])
        xyz, region = csr.node_xyz[keep], csr.node_region[keep]
        kk = csr.k if k is None else k
        d = dense_rows(xyz, region, None, first, counts, max_nodes=max_nodes, k=kk)
        d["nbr"] = _knn_real(np.ascontiguousarray(d["x"][:, :, :3]), counts, kk)
        return d
    if k is not None and k != csr.k:
        raise ValueError(f"densify: k={k} differs from the graphs' k={csr.k} (only inside_only rebuilds neighbours)")
    ptr = csr.node_ptr
    return dense_rows(csr.node_xyz, csr.node_region, csr.nbr, ptr[:-1], np.diff(ptr), max_nodes=max_nodes, k=csr.k)


def dense_rows(xyz, region, nbr, first, counts, *, max_nodes: int, k: int) -> dict[str, np.ndarray]:
    """Padded batch of the graphs whose nodes are rows first[i] : first[i] + counts[i] of the node arrays.

    xyz (M, 3) float32, region (M,) uint8, nbr (M, k) uint8 or None (then the batch's nbr is left to the
    caller). The graphs may be any rows of a CSR (a batch gathered straight from a cache, no copy of the
    CSR first). Raises ValueError when a graph has more than max_nodes nodes.
    """
    from gtg_data.graphs.kernels import densify_kernel

    first = np.ascontiguousarray(first, np.int64)
    counts = np.ascontiguousarray(counts, np.int64)
    b = len(first)
    if b and counts.max(initial=0) > max_nodes:
        worst = int(np.argmax(counts))
        raise ValueError(f"graph {worst} has {int(counts[worst])} nodes, more than max_nodes={max_nodes}")
    x = np.empty((b, max_nodes, 5), np.float32)
    nb = np.empty((b, max_nodes, k), np.int64)
    mask = np.empty((b, max_nodes), bool)
    src_nbr = np.zeros((0, k), np.uint8) if nbr is None else _plain(nbr)
    if nbr is not None and src_nbr.shape[1] != k:
        raise ValueError(f"dense_rows: nbr has {src_nbr.shape[1]} columns, expected k={k}")
    densify_kernel(_plain(xyz), _plain(region), src_nbr, first, counts, max_nodes, k, x, nb, mask)
    return {"x": x, "nbr": nb, "mask": mask}


def _plain(a: np.ndarray) -> np.ndarray:
    """a as a plain ndarray (a view of a memory map keeps its data, drops the subclass numba does not type)."""
    return a.view(np.ndarray) if type(a) is not np.ndarray else a


def densify_reference(csr: CSRGraphs, *, max_nodes: int = 140, inside_only: bool = False,
                      k: int | None = None) -> dict[str, np.ndarray]:
    """densify in NumPy (the reference the compiled densify is tested against): one np.take row gather per array."""
    ptr = csr.node_ptr
    b = len(ptr) - 1
    reg = csr.node_region
    kk = csr.k if k is None else k
    if inside_only:
        keep = np.flatnonzero(reg == REGION_INSIDE)
        counts = np.bincount(csr.graph_of_node()[keep], minlength=b).astype(np.int64)
        first = np.zeros(b, np.int64)
        np.cumsum(counts[:-1], out=first[1:])
    else:
        keep = None
        counts = np.diff(ptr)
        first = ptr[:-1]
    if b and counts.max(initial=0) > max_nodes:
        worst = int(np.argmax(counts))
        raise ValueError(f"graph {worst} has {int(counts[worst])} nodes, more than max_nodes={max_nodes}")
    slot = np.arange(max_nodes, dtype=np.int64)
    mask = slot[None, :] < counts[:, None]  # (B, N): real nodes fill the first `count` slots
    m = len(reg) if keep is None else len(keep)
    src = np.where(mask, first[:, None] + slot[None, :], m).reshape(-1)  # row m = the zero padding row
    feats = np.zeros((m + 1, 5), np.float32)
    r = reg if keep is None else reg[keep]
    feats[:m, :3] = csr.node_xyz if keep is None else csr.node_xyz[keep]
    feats[:m, 3] = r == REGION_INSIDE
    feats[:m, 4] = r != REGION_INSIDE
    x = feats.take(src, axis=0).reshape(b, max_nodes, 5)
    if inside_only:
        nbr = _knn_real(np.ascontiguousarray(x[:, :, :3]), counts, kk)
    else:
        nb = np.empty((m + 1, kk), np.int64)
        nb[:m] = csr.nbr
        nb[m] = 0
        nbr = nb.take(src, axis=0).reshape(b, max_nodes, kk)
        pad = ~mask
        nbr[pad] = np.broadcast_to(slot[None, :], (b, max_nodes))[pad][:, None]
    return {"x": x, "nbr": nbr, "mask": mask}
