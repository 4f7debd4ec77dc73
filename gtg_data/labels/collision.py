"""Vectorised point-in-gripper tests: which gripper box each grasp hits and how many points lie between the jaws.

Points go into each gripper frame with q = R^T (p - t) and are compared with the boxes' affine bounds
(gripper.py). Work is done on chunks of spatially sorted grasps; each chunk first keeps only the points in
the chunk's bounding box grown by the gripper reach (lossless), so memory stays at chunk x local points.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gtg_data.labels.gripper import Gripper


@dataclass
class PointCounts:
    """Per grasp: first colliding box (-1 none), points in the union of collision boxes, points inside."""

    part: np.ndarray  # int8
    n_collision: np.ndarray  # int32
    n_inner: np.ndarray  # int32


def _inside(q: np.ndarray, b: np.ndarray, closed: np.ndarray) -> np.ndarray:
    """(g, p) mask of points q (g, p, 3) inside boxes b (g, 6) with per-bound closed flags (6,)."""
    m = None
    for axis in range(3):
        v = q[..., axis]
        lo = b[:, 2 * axis, None]
        hi = b[:, 2 * axis + 1, None]
        a = (v >= lo) if closed[2 * axis] else (v > lo)
        a &= (v <= hi) if closed[2 * axis + 1] else (v < hi)
        m = a if m is None else (m & a)
    return m


def spatial_order(t: np.ndarray, cell: float = 0.05) -> np.ndarray:
    """Grasp order that keeps nearby grasps in the same chunk (lexicographic on 5 cm cells)."""
    if len(t) == 0:
        return np.zeros(0, np.int64)
    key = np.floor((t - t.min(axis=0)) / cell).astype(np.int64)
    return np.lexsort((key[:, 2], key[:, 1], key[:, 0]))


def count_points(
    R: np.ndarray,
    t: np.ndarray,
    w: np.ndarray,
    d: np.ndarray,
    h: np.ndarray,
    points: np.ndarray,
    gripper: Gripper,
    inner_points: np.ndarray | None = None,
    chunk: int = 128,
) -> PointCounts:
    """Point counts of `points` (P,3) in G grippers (R (G,3,3), t (G,3), w/d/h (G,)).

    `inner_points` (P,) bool restricts the inner (empty) count to a subset of the points (None: all).
    """
    G = len(t)
    part = np.full(G, -1, np.int8)
    n_coll = np.zeros(G, np.int32)
    n_inner = np.zeros(G, np.int32)
    if G == 0 or len(points) == 0:
        return PointCounts(part, n_coll, n_inner)
    points = np.asarray(points, np.float32)
    bounds = gripper.all_bounds(w, d, h).astype(np.float32)  # (G, B+1, 6)
    closed = gripper.closed_flags()
    reach = gripper.reach(w, d, h)
    nb = len(gripper.boxes)
    order = spatial_order(t)
    R32 = np.asarray(R, np.float32)
    t32 = np.asarray(t, np.float32)
    for s in range(0, G, chunk):
        idx = order[s : s + chunk]
        r = reach[idx].max()
        lo = t32[idx].min(axis=0) - r
        hi = t32[idx].max(axis=0) + r
        local = np.all((points >= lo) & (points <= hi), axis=1)
        if not local.any():
            continue
        p = points[local]
        q = (p[None, :, :] - t32[idx, None, :]) @ R32[idx]  # (g, p, 3) gripper frame
        union = None
        first = np.full(len(idx), -1, np.int8)
        for bi in range(nb):
            m = _inside(q, bounds[idx, bi], closed[bi])
            hit = m.any(axis=1)
            first[(first < 0) & hit] = bi
            union = m if union is None else (union | m)
        inner = _inside(q, bounds[idx, nb], closed[nb])
        if inner_points is not None:
            inner &= inner_points[local][None, :]
        part[idx] = first
        n_coll[idx] = union.sum(axis=1)
        n_inner[idx] = inner.sum(axis=1)
    return PointCounts(part, n_coll, n_inner)


def boxes_hit_table(
    R: np.ndarray,
    t: np.ndarray,
    box_bounds: np.ndarray,
    camera_to_table: np.ndarray,
    half_size: float = 0.5,
    thickness: float = 0.05,
) -> np.ndarray:
    """(G, B) bool: gripper box b of grasp g overlaps the table slab (x, y in [-half, half], z in [-thick, 0]).

    Exact geometry (separating axes of the slab's faces) instead of the evaluator's 8 mm table lattice;
    used where the lattice would cost too much (dense collision labels). box_bounds: (G, B, 6).
    """
    lo, hi = box_bounds[..., 0::2], box_bounds[..., 1::2]  # (G, B, 3) gripper frame
    centre = 0.5 * (lo + hi)
    half = 0.5 * np.clip(hi - lo, 0, None)
    Rt = camera_to_table[:3, :3] @ np.asarray(R, np.float64)  # (G, 3, 3) gripper -> table
    t_tab = np.einsum("ij,gj->gi", camera_to_table[:3, :3], np.asarray(t, np.float64)) + camera_to_table[:3, 3]
    c = np.einsum("gij,gbj->gbi", Rt, centre) + t_tab[:, None, :]
    r = np.einsum("gij,gbj->gbi", np.abs(Rt), half)  # (G, B, 3) half extent along table axes
    s_lo = np.array([-half_size, -half_size, -thickness])
    s_hi = np.array([half_size, half_size, 0.0])
    return np.all((c - r < s_hi) & (c + r > s_lo), axis=2) & np.all(half > 0, axis=2)
