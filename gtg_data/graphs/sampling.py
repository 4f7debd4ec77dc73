"""Batched farthest point sampling and kNN over padded (B, n, 3) arrays: all graphs advance together.

numpy for the elementwise passes (on this class of 2-core machine it beat torch's threaded kernels
by 5-10x for these sizes), torch.topk for the neighbour selection.
"""

from __future__ import annotations

import numpy as np
import torch


def _plane_sq_dist(X, Y, Z, px, py, pz, out, tmp):
    """(X-px)^2 + (Y-py)^2 + (Z-pz)^2 into out; the one operation order used everywhere (bit-identical results)."""
    np.subtract(X, px, out=out)
    np.multiply(out, out, out=out)
    np.subtract(Y, py, out=tmp)
    np.multiply(tmp, tmp, out=tmp)
    np.add(out, tmp, out=out)
    np.subtract(Z, pz, out=tmp)
    np.multiply(tmp, tmp, out=tmp)
    np.add(out, tmp, out=out)
    return out


def sq_dist(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Squared Euclidean distance, broadcasting a (..., 3) against b (..., 3), same operation order as above."""
    dx = a[..., 0] - b[..., 0]
    dy = a[..., 1] - b[..., 1]
    dz = a[..., 2] - b[..., 2]
    out = dx * dx
    out += dy * dy
    out += dz * dz
    return out


def fps_padded(xyz: np.ndarray, valid: np.ndarray, m: int) -> tuple[np.ndarray, np.ndarray]:
    """Farthest point sampling of up to m points per row of a padded batch.

    xyz (B, n, 3) float32, valid (B, n) bool. Start: the valid point nearest the row's centroid
    (deterministic; exact ties go to the lower index). Each step picks the point farthest from those
    already picked (first index on ties). Returns sel (B, m) int64 indices into n and keep (B, m)
    bool (False past the row's point count). Coordinates are kept as three contiguous (B, n) planes
    updated in place, so one step is a few passes over B x n floats.
    """
    xyz = np.asarray(xyz, np.float32)
    valid = np.asarray(valid, bool)
    b, n, _ = xyz.shape
    counts = valid.sum(1)
    steps = min(m, n)
    sel = np.zeros((b, m), np.int64)
    keep = np.arange(m)[None, :] < np.minimum(counts, m)[:, None]
    if b == 0 or steps == 0:
        return sel, keep
    X, Y, Z = (np.ascontiguousarray(xyz[..., c]) for c in range(3))
    cnt = np.maximum(counts, 1)
    # centroid summed in float64 (insensitive to padding and summation order), then float32
    centroid = [(np.where(valid, P, 0).sum(1, dtype=np.float64) / cnt).astype(np.float32)[:, None] for P in (X, Y, Z)]
    buf, tmp = np.empty_like(X), np.empty_like(X)
    d0 = _plane_sq_dist(X, Y, Z, *centroid, buf, tmp)
    d0[~valid] = np.inf
    cur = d0.argmin(1)
    mind = np.where(valid, np.float32(np.inf), np.float32(-1.0)).astype(np.float32)
    rows = np.arange(b)
    for s in range(steps):  # one step for all graphs at once
        sel[:, s] = cur
        d = _plane_sq_dist(X, Y, Z, X[rows, cur][:, None], Y[rows, cur][:, None], Z[rows, cur][:, None], buf, tmp)
        np.minimum(mind, d, out=mind)
        mind[rows, cur] = -1.0  # never pick a point twice, even among exact duplicates
        cur = mind.argmax(1)
    return sel, keep


def knn_padded(xyz: np.ndarray, num_nodes: np.ndarray, k: int) -> np.ndarray:
    """k nearest neighbours (no self) of every slot of a padded batch, as local indices (B, n, k) int64.

    Neighbours are the true nearest by Euclidean distance, nearest first. A node with fewer than k
    other nodes repeats its nearest real neighbour in the missing slots, and a lone node points to
    itself: both are neutral under max aggregation. Padding slots point to themselves.
    """
    xyz = np.asarray(xyz, np.float32)
    num_nodes = np.asarray(num_nodes, np.int64)
    b, n, _ = xyz.shape
    idx = np.arange(n)
    valid = idx[None, :] < num_nodes[:, None]
    d = sq_dist(xyz[:, :, None, :], xyz[:, None, :, :])
    d[~np.broadcast_to(valid[:, None, :], d.shape)] = np.inf
    d[:, idx, idx] = np.inf
    kk = min(k, max(n - 1, 1))
    order = _smallest_stable(d, kk)
    if kk < k:
        order = np.concatenate([order, np.repeat(order[:, :, :1], k - kk, axis=2)], axis=2)
    real = np.arange(k)[None, None, :] < np.maximum(num_nodes - 1, 0)[:, None, None]  # real neighbour slots
    fill = np.where(num_nodes[:, None] >= 2, order[:, :, 0], idx[None, :])  # (B, n)
    nbr = np.where(real, order, fill[:, :, None])
    return np.where(valid[:, :, None], nbr, idx[None, :, None])


def _smallest_stable(d: np.ndarray, kk: int) -> np.ndarray:
    """Indices of the kk smallest entries of each row of d (B, n, n), ordered by (value, index).

    The same result as a stable argsort truncated to kk, at the cost of a top-k: ties with the kk-th
    value are resolved towards the lower index, so the output does not depend on the top-k algorithm.
    """
    b, n, _ = d.shape
    thr = torch.topk(torch.from_numpy(d), kk, dim=2, largest=False, sorted=True).values.numpy()[..., -1:]
    lt = d < thr
    eq = d == thr
    need = kk - lt.sum(-1, keepdims=True)
    chosen = lt | (eq & (np.cumsum(eq, axis=-1, dtype=np.int32) <= need))
    cols = np.nonzero(chosen.reshape(-1, n))[1].reshape(b, n, kk)  # ascending index within each row
    dsel = np.take_along_axis(d, cols, axis=2)
    return np.take_along_axis(cols, np.argsort(dsel, axis=2, kind="stable"), axis=2)


def pad_groups(values: np.ndarray, groups: np.ndarray, counts: np.ndarray, starts: np.ndarray,
               width: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Padded (len(groups), width, 3) copy of the rows of values owned by each listed group.

    values are sorted by group; starts/counts give each group's run. Returns the padded array,
    its validity mask and the flat row index of every padded slot (-1 for padding).
    """
    c = counts[groups]
    pos = np.arange(width)[None, :]
    valid = pos < c[:, None]
    flat = np.where(valid, starts[groups][:, None] + pos, -1)
    out = np.zeros((len(groups), width, 3), np.float32)
    out[valid] = values[flat[valid]]
    return out, valid, flat
