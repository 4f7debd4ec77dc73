"""Batched farthest point sampling and kNN over padded (B, n, 3) arrays: all graphs advance together.

numpy only: for these sizes its in-place SIMD passes beat torch's kernels (threaded or not), and
kk rounds of argmin beat torch.topk / np.argpartition for the neighbour selection.
"""

from __future__ import annotations

import numpy as np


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
    bool (False past the row's point count).
    """
    xyz = np.asarray(xyz, np.float32)
    return fps_planes(np.ascontiguousarray(np.moveaxis(xyz, 2, 0)), np.asarray(valid, bool), m)


def fps_planes(planes: np.ndarray, valid: np.ndarray, m: int) -> tuple[np.ndarray, np.ndarray]:
    """fps_padded on coordinate planes (3, B, n) float32 (C-contiguous; not modified).

    Every step is a few in-place passes over preallocated (B, n) buffers: callers size B x n so those
    buffers stay in the CPU's L2 cache (GraphConfig.max_batch_points).
    """
    _, b, n = planes.shape
    counts = valid.sum(1)
    steps = min(m, n)
    sel = np.zeros((b, m), np.int64)
    keep = np.arange(m)[None, :] < np.minimum(counts, m)[:, None]
    if b == 0 or steps == 0:
        return sel, keep
    X, Y, Z = planes
    flat = planes.reshape(3, -1)
    cnt = np.maximum(counts, 1)
    # centroid summed in float64 (insensitive to padding and summation order), then float32
    centroid = [(np.where(valid, P, 0).sum(1, dtype=np.float64) / cnt).astype(np.float32)[:, None] for P in (X, Y, Z)]
    buf, tmp = np.empty_like(X), np.empty_like(X)
    d0 = _plane_sq_dist(X, Y, Z, *centroid, buf, tmp)
    d0[~valid] = np.inf
    cur = d0.argmin(1)
    mind = np.where(valid, np.float32(np.inf), np.float32(-1.0)).astype(np.float32)
    mflat = mind.reshape(-1)
    base = np.arange(b) * n
    minimum = np.minimum
    for s in range(steps):  # one step for all graphs at once
        sel[:, s] = cur
        if s == steps - 1:
            break  # the last pick needs no distance update
        at = base + cur
        px, py, pz = flat[:, at][:, :, None]
        d = _plane_sq_dist(X, Y, Z, px, py, pz, buf, tmp)
        minimum(mind, d, out=mind)
        mflat[at] = -1.0  # never pick a point twice, even among exact duplicates
        cur = mind.argmax(1)
    return sel, keep


def pair_sq_dist(X: np.ndarray, Y: np.ndarray, Z: np.ndarray) -> np.ndarray:
    """(B, n, n) squared distances between the points of each row, from (B, n) coordinate planes.

    Same per-element operation order as sq_dist (dx*dx + dy*dy, then + dz*dz), so bit-identical to it.
    """
    d = np.subtract(X[:, :, None], X[:, None, :])
    np.multiply(d, d, out=d)
    tmp = np.subtract(Y[:, :, None], Y[:, None, :])
    np.multiply(tmp, tmp, out=tmp)
    np.add(d, tmp, out=d)
    np.subtract(Z[:, :, None], Z[:, None, :], out=tmp)
    np.multiply(tmp, tmp, out=tmp)
    np.add(d, tmp, out=d)
    return d


_FAR = np.float32(1e30)  # padding coordinate: its squared distance to any real node overflows to +inf
_FAR_SAFE = 1e15  # real coordinates below this magnitude keep (x - _FAR)^2 == inf exactly


def knn_padded(xyz: np.ndarray, num_nodes: np.ndarray, k: int) -> np.ndarray:
    """k nearest neighbours (no self) of every slot of a padded batch, as local indices (B, n, k) int64.

    Neighbours are the true nearest by Euclidean distance, nearest first, ties to the lower index. A
    node with fewer than k other nodes repeats its nearest real neighbour in the missing slots, and a
    lone node points to itself: both are neutral under max aggregation. Padding slots point to themselves.
    """
    xyz = np.asarray(xyz, np.float32)
    num_nodes = np.asarray(num_nodes, np.int64)
    return knn_planes(np.ascontiguousarray(np.moveaxis(xyz, 2, 0)), num_nodes, k)


def knn_planes(planes: np.ndarray, num_nodes: np.ndarray, k: int) -> np.ndarray:
    """knn_padded on coordinate planes (3, B, n) float32 (the padding slots of planes are overwritten)."""
    _, b, n = planes.shape
    idx = np.arange(n)
    valid = idx[None, :] < num_nodes[:, None]
    if b == 0 or n == 0:
        return np.broadcast_to(idx[None, :, None], (b, n, k)).copy()
    pad = ~valid
    far = not pad.any() or float(np.abs(planes[:, valid]).max(initial=0.0)) < _FAR_SAFE
    if far:  # padding columns become +inf through the arithmetic itself (no masking pass)
        planes[:, pad] = _FAR
    X, Y, Z = planes
    with np.errstate(over="ignore"):  # the intended overflow of padding distances to +inf
        d = pair_sq_dist(X, Y, Z)
    if not far:
        d[np.broadcast_to(pad[:, None, :], d.shape)] = np.inf
    d.reshape(b, n * n)[:, :: n + 1] = np.inf  # no self loops
    kk = min(k, max(n - 1, 1))
    order = _smallest_stable(d.reshape(b * n, n), kk).reshape(b, n, kk)
    if kk < k:
        order = np.concatenate([order, np.repeat(order[:, :, :1], k - kk, axis=2)], axis=2)
    real = np.arange(k)[None, None, :] < np.maximum(num_nodes - 1, 0)[:, None, None]  # real neighbour slots
    fill = np.where(num_nodes[:, None] >= 2, order[:, :, 0], idx[None, :])  # (B, n)
    nbr = np.where(real, order, fill[:, :, None])
    return np.where(valid[:, :, None], nbr, idx[None, :, None])


def _smallest_stable(d: np.ndarray, kk: int) -> np.ndarray:
    """Indices of the kk smallest entries of each row of d (R, n), ordered by (value, index); d is consumed.

    The same result as a stable argsort truncated to kk: kk rounds of argmin (which returns the first
    index among equal minima) each followed by masking the chosen entry with +inf. Exact for every
    finite entry; once a row runs out of finite entries the remaining picks are unspecified (knn_padded
    overwrites those slots). kk passes of a SIMD argmin beat a top-k (torch or argpartition) here.
    """
    r, n = d.shape
    out = np.empty((r, kk), np.int64)
    flat = d.reshape(-1)
    base = np.arange(r, dtype=np.int64) * n
    for j in range(kk):
        a = d.argmin(1)
        out[:, j] = a
        flat[base + a] = np.inf
    return out


def pad_planes(planes: np.ndarray, groups: np.ndarray, counts: np.ndarray, starts: np.ndarray, *,
               width: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Padded coordinate planes (3, len(groups), width) of the rows owned by each listed group.

    planes (3, F) holds point coordinates sorted by group; starts/counts give each group's run.
    Returns the padded planes (padding slots repeat a real point: inert, they are masked), the
    validity mask and the flat row index of every padded slot (-1 for padding).
    """
    c = counts[groups]
    pos = np.arange(width)[None, :]
    valid = pos < c[:, None]
    flat = np.where(valid, starts[groups][:, None] + pos, -1)
    return take_planes(planes, np.maximum(flat, 0)), valid, flat


def take_planes(planes: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """planes[:, idx] for coordinate planes (3, F) and any integer index array, one 1-D take per plane
    (several times faster than numpy's fancy indexing / take along axis 1)."""
    out = np.empty((3, *np.shape(idx)), planes.dtype)
    for i in range(3):
        np.take(planes[i], idx, out=out[i])
    return out
