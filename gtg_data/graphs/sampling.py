"""Batched farthest point sampling and kNN over padded (B, n, 3) tensors: all graphs advance together."""

from __future__ import annotations

import numpy as np
import torch


def sq_dist(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Squared Euclidean distance with a fixed operation order (dx*dx + dy*dy + dz*dz), broadcasting a vs b."""
    d = a - b
    return d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1] + d[..., 2] * d[..., 2]


def fps_padded(xyz: torch.Tensor, valid: torch.Tensor, m: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Farthest point sampling of up to m points per row of a padded batch.

    xyz (B, n, 3) float32, valid (B, n) bool. Start: the valid point nearest the row's centroid
    (deterministic and independent of point order except for exact ties, which go to the lower index).
    Each step picks the point farthest from those already picked (first index on ties).
    Returns sel (B, m) int64 indices into n and keep (B, m) bool (False past the row's point count).
    """
    b, n, _ = xyz.shape
    counts = valid.sum(1)
    steps = min(m, n)
    sel = torch.zeros((b, m), dtype=torch.int64)
    keep = torch.arange(m)[None, :] < counts.clamp(max=m)[:, None]
    if b == 0 or steps == 0:
        return sel, keep
    vf = valid.to(xyz.dtype)
    centroid = (xyz * vf[..., None]).sum(1) / counts.clamp(min=1).to(xyz.dtype)[:, None]
    d0 = sq_dist(xyz, centroid[:, None, :])
    d0 = torch.where(valid, d0, torch.full_like(d0, float("inf")))
    cur = d0.argmin(1)
    mind = torch.where(valid, torch.full_like(d0, float("inf")), torch.full_like(d0, -1.0))
    rows = torch.arange(b)
    for s in range(steps):  # one step for all graphs at once
        sel[:, s] = cur
        p = xyz[rows, cur]
        torch.minimum(mind, sq_dist(xyz, p[:, None, :]), out=mind)
        mind[rows, cur] = -1.0  # never pick a point twice, even among exact duplicates
        cur = mind.argmax(1)
    return sel, keep


def knn_padded(xyz: torch.Tensor, num_nodes: torch.Tensor, k: int) -> torch.Tensor:
    """k nearest neighbours (no self) of every slot of a padded batch, as local indices (B, n, k) int64.

    Neighbours are the true nearest by Euclidean distance, ties to the lower index (stable sort).
    A node with fewer than k other nodes repeats its nearest real neighbour in the missing slots, and
    a lone node points to itself: both are neutral under max aggregation. Padding slots point to
    themselves.
    """
    b, n, _ = xyz.shape
    idx = torch.arange(n)
    valid = idx[None, :] < num_nodes[:, None]
    d = sq_dist(xyz[:, :, None, :], xyz[:, None, :, :])
    d = d.masked_fill(~valid[:, None, :], float("inf"))
    d.diagonal(dim1=1, dim2=2).fill_(float("inf"))
    kk = min(k, max(n - 1, 1))
    order = torch.sort(d, dim=2, stable=True).indices[:, :, :kk]
    if kk < k:
        order = torch.cat([order, order[:, :, :1].expand(b, n, k - kk)], dim=2)
    slot = torch.arange(k)
    real = slot[None, None, :] < (num_nodes - 1).clamp(min=0)[:, None, None]  # (B,1,k): real neighbour slots
    fill = torch.where(num_nodes[:, None] >= 2, order[:, :, 0], idx[None, :].expand(b, n))  # (B, n)
    nbr = torch.where(real, order, fill[:, :, None])
    self_idx = idx[None, :, None].expand(b, n, k)
    return torch.where(valid[:, :, None], nbr, self_idx)


def pad_groups(values: np.ndarray, group: np.ndarray, groups: np.ndarray, counts: np.ndarray,
               starts: np.ndarray, width: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Padded (len(groups), width, 3) copy of the rows of values owned by each listed group.

    values are sorted by group; starts/counts give each group's run. Returns the padded array,
    its validity mask and the flat row index of every padded slot (-1 for padding).
    """
    g = len(groups)
    c = counts[groups]
    pos = np.arange(width)[None, :]
    valid = pos < c[:, None]
    flat = np.where(valid, starts[groups][:, None] + pos, -1)
    out = np.zeros((g, width, 3), np.float32)
    out[valid] = values[flat[valid]]
    return out, valid, flat
