"""Vectorised CSR graph-block helpers: select graphs from a block, concatenate blocks, densify to (B, 140, .).

The helpers are duck-typed on the CSR layout of docs/ARCHITECTURE.md (node_xyz (M,3), node_region (M,),
nbr (M,k) local index, node_ptr (N+1,)), so they accept gtg_data.graphs.CSRGraphs as well as CSRBlock.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class CSRBlock:
    """A run of graphs in CSR layout (the same fields as gtg_data.graphs.CSRGraphs)."""

    node_xyz: np.ndarray  # (M, 3) float32, gripper frame
    node_region: np.ndarray  # (M,) uint8, 0 inside / 1 outside
    nbr: np.ndarray  # (M, k) uint8, local neighbour index within the graph
    node_ptr: np.ndarray  # (N + 1,) int64

    def __len__(self) -> int:
        return len(self.node_ptr) - 1


def _ranges(starts: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """Concatenation of arange(s, s + c) for each (s, c), without a Python loop."""
    counts = counts.astype(np.int64)
    total = int(counts.sum())
    if total == 0:
        return np.zeros(0, dtype=np.int64)
    offs = np.repeat(np.cumsum(counts) - counts, counts)
    return np.repeat(starts.astype(np.int64), counts) + (np.arange(total, dtype=np.int64) - offs)


def take_graphs(csr, idx: np.ndarray) -> CSRBlock:
    """The graphs `idx` (positions within `csr`) as a new compact CSRBlock, in the order given."""
    idx = np.asarray(idx, dtype=np.int64)
    ptr = np.asarray(csr.node_ptr, dtype=np.int64)
    starts = ptr[idx]
    counts = ptr[idx + 1] - starts
    nodes = _ranges(starts, counts)
    new_ptr = np.zeros(len(idx) + 1, dtype=np.int64)
    np.cumsum(counts, out=new_ptr[1:])
    return CSRBlock(  # np.take: ~3x faster than fancy indexing for these row gathers, same result
        node_xyz=np.asarray(csr.node_xyz).take(nodes, axis=0),
        node_region=np.asarray(csr.node_region).take(nodes, axis=0),
        nbr=np.asarray(csr.nbr).take(nodes, axis=0),
        node_ptr=new_ptr,
    )


def concat_blocks(blocks: list) -> CSRBlock:
    """Concatenate CSR blocks end to end (node pointers shifted)."""
    if not blocks:
        return CSRBlock(np.zeros((0, 3), np.float32), np.zeros(0, np.uint8), np.zeros((0, 5), np.uint8),
                        np.zeros(1, np.int64))
    ptrs, shift = [np.zeros(1, dtype=np.int64)], 0
    for b in blocks:
        p = np.asarray(b.node_ptr, dtype=np.int64)
        ptrs.append(p[1:] - p[0] + shift)
        shift += int(p[-1] - p[0])
    return CSRBlock(
        node_xyz=np.concatenate([np.asarray(b.node_xyz)[b.node_ptr[0]:b.node_ptr[-1]] for b in blocks]),
        node_region=np.concatenate([np.asarray(b.node_region)[b.node_ptr[0]:b.node_ptr[-1]] for b in blocks]),
        nbr=np.concatenate([np.asarray(b.nbr)[b.node_ptr[0]:b.node_ptr[-1]] for b in blocks]),
        node_ptr=np.concatenate(ptrs),
    )


def _knn_real(xyz: np.ndarray, counts: np.ndarray, k: int) -> np.ndarray:
    """kNN among the first counts[i] slots of each dense graph, with the graph builder's semantics (B, N, k)."""
    from gtg_data.graphs.sampling import knn_padded

    return np.asarray(knn_padded(xyz, counts.astype(np.int64), k), dtype=np.int64)


def slice_graphs(csr, start: int, stop: int) -> CSRBlock:
    """Graphs [start, stop) of `csr` as a view (no copy): same node arrays, a slice of node_ptr."""
    return CSRBlock(csr.node_xyz, csr.node_region, csr.nbr, np.asarray(csr.node_ptr)[start:stop + 1])


def densify(csr, max_nodes: int = 140, inside_only: bool = False, k: int | None = None) -> dict[str, np.ndarray]:
    """Dense arrays of all graphs in `csr`: x (B,N,5) float32 [x,y,z,inside,outside], nbr (B,N,k) int64, mask (B,N).

    Padding slots are zero features, neighbours pointing to themselves and mask False (as
    gtg_data.graphs.csr_to_dense); real nodes only ever point at real nodes, so padding never reaches them.
    With `inside_only`, outside nodes are dropped and the kNN graph is rebuilt among the inside nodes
    (the ablation's "inside points only" input). Built as one row gather per array (np.take), which is
    several times faster than scattering into the padded arrays.
    """
    ptr = np.asarray(csr.node_ptr, dtype=np.int64)
    b = len(ptr) - 1
    region = np.asarray(csr.node_region)
    nbr_src = np.asarray(csr.nbr)
    kk = nbr_src.shape[1] if k is None else k
    a0, a1 = int(ptr[0]), int(ptr[-1])
    reg = region[a0:a1]
    if inside_only:
        keep = np.flatnonzero(reg == 0)
        gid = np.searchsorted(ptr, keep + a0, side="right") - 1
        counts = np.bincount(gid, minlength=b).astype(np.int64)
        first = np.zeros(b, np.int64)
        np.cumsum(counts[:-1], out=first[1:])
    else:
        keep = None
        counts = np.diff(ptr)
        first = ptr[:-1] - a0
    if b and counts.max(initial=0) > max_nodes:
        raise ValueError(f"a graph has {int(counts.max())} nodes, more than max_nodes={max_nodes}")
    slot = np.arange(max_nodes, dtype=np.int64)
    mask = slot[None, :] < counts[:, None]  # (B, N): real nodes fill the first `count` slots
    m = len(reg) if keep is None else len(keep)
    src = np.where(mask, first[:, None] + slot[None, :], m).reshape(-1)  # row m = the zero padding row
    feats = np.zeros((m + 1, 5), np.float32)
    xyz = np.asarray(csr.node_xyz)[a0:a1]
    r = reg if keep is None else reg[keep]
    feats[:m, :3] = xyz if keep is None else xyz[keep]
    feats[:m, 3] = r == 0
    feats[:m, 4] = r != 0
    x = feats.take(src, axis=0).reshape(b, max_nodes, 5)
    if inside_only:
        nbr = _knn_real(np.ascontiguousarray(x[:, :, :3]), counts, kk)
    else:
        nb = np.empty((m + 1, kk), np.int64)
        nb[:m] = nbr_src[a0:a1]
        nb[m] = 0
        nbr = nb.take(src, axis=0).reshape(b, max_nodes, kk)
        pad = ~mask
        nbr[pad] = np.broadcast_to(slot[None, :], (b, max_nodes))[pad][:, None]
    return {"x": x, "nbr": nbr, "mask": mask}
