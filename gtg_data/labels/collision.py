"""Vectorised point-in-gripper tests: which gripper box each grasp hits and how many points lie between the jaws.

Points go into each gripper frame with q = R^T (p - t) and are compared with the boxes' affine bounds
(gripper.py). Work is done on chunks of spatially sorted grasps; each chunk first keeps only the points in
the chunk's bounding box grown by the gripper reach (lossless). The per-grasp point loop is a compiled kernel
(`_count_kernel`); `count_points_reference` is the NumPy form it must equal (tests), which holds chunk x local
points in memory. Both compute q in float32 as three products summed left to right, so they agree bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gtg_data.geometry import column_bounds
from gtg_data.jit import kernel
from gtg_data.labels.gripper import Gripper


@dataclass(frozen=True, kw_only=True)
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


def _gripper_frame(p: np.ndarray, t: np.ndarray, R: np.ndarray) -> np.ndarray:
    """(g, p, 3) float32 q = R^T (p - t), each component (dx R0k + dy R1k) + dz R2k like the kernel."""
    dl = p[None, :, :] - t[:, None, :]
    return np.stack([(dl[..., 0] * R[:, None, 0, k] + dl[..., 1] * R[:, None, 1, k]) + dl[..., 2] * R[:, None, 2, k]
                     for k in range(3)], axis=-1)


@kernel
def _count_kernel(points, ws_points, cell_start, grid_lo, cell, gdims, t, R, bounds, closed, box_lo,
                  box_hi, ulo, uhi, ws_lo, ws_hi, use_ws, owner, inner_k, part, n_coll, n_inner):
    """Per grasp g: first box hit, points in the union of boxes, points in the inner region (the last box).

    Points are binned in a uniform grid and stored cell after cell (points[cell_start[c]:cell_start[c + 1]]
    are cell c's); a grasp visits the cells its camera-frame box (box_lo, box_hi: the AABB of all its gripper
    boxes, with a margin over float32 rounding) overlaps, skips a cell whose bounding sphere, moved into the
    gripper frame, misses the boxes' union (ulo, uhi, gripper frame; lossless: the sphere holds the cell's
    points and the margin exceeds the float32 rounding of q), and skips points outside the camera-frame box
    before the gripper-frame transform. use_ws: only points strictly inside the grasp's workspace box (ws_lo,
    ws_hi; ws_points, float64) are tested. inner_k[g] >= 0: the inner count takes only points with
    owner == inner_k[g]. The counts and the first box do not depend on the order points are visited in.
    """
    nbox = bounds.shape[1] - 1
    q = np.empty(3, np.float32)
    qc = np.empty(3)
    reach = cell * np.sqrt(3.0) / 2.0 * (1.0 + 1e-5) + 1e-5  # the cell's bounding sphere, with the margin
    for g in range(t.shape[0]):
        first = -1
        nc = 0
        ni = 0
        tg0, tg1, tg2 = np.float64(t[g, 0]), np.float64(t[g, 1]), np.float64(t[g, 2])
        lo0 = int(np.floor((box_lo[g, 0] - grid_lo[0]) / cell))
        lo1 = int(np.floor((box_lo[g, 1] - grid_lo[1]) / cell))
        lo2 = int(np.floor((box_lo[g, 2] - grid_lo[2]) / cell))
        hi0 = int(np.floor((box_hi[g, 0] - grid_lo[0]) / cell))
        hi1 = int(np.floor((box_hi[g, 1] - grid_lo[1]) / cell))
        hi2 = int(np.floor((box_hi[g, 2] - grid_lo[2]) / cell))
        for a0 in range(max(lo0, 0), min(hi0 + 1, gdims[0])):
            for a1 in range(max(lo1, 0), min(hi1 + 1, gdims[1])):
                for a2 in range(max(lo2, 0), min(hi2 + 1, gdims[2])):
                    cid = (a0 * gdims[1] + a1) * gdims[2] + a2
                    if cell_start[cid] == cell_start[cid + 1]:
                        continue
                    cx = grid_lo[0] + (a0 + 0.5) * cell - tg0
                    cy = grid_lo[1] + (a1 + 0.5) * cell - tg1
                    cz = grid_lo[2] + (a2 + 0.5) * cell - tg2
                    e2 = 0.0
                    for k in range(3):
                        qc[k] = (cx * R[g, 0, k] + cy * R[g, 1, k]) + cz * R[g, 2, k]
                        e = max(ulo[g, k] - qc[k], qc[k] - uhi[g, k], 0.0)
                        e2 += e * e
                    if e2 > reach * reach:
                        continue
                    for j in range(cell_start[cid], cell_start[cid + 1]):
                        if (points[j, 0] < box_lo[g, 0] or points[j, 0] > box_hi[g, 0] or points[j, 1] < box_lo[g, 1]
                                or points[j, 1] > box_hi[g, 1] or points[j, 2] < box_lo[g, 2]
                                or points[j, 2] > box_hi[g, 2]):
                            continue
                        dx = points[j, 0] - t[g, 0]
                        dy = points[j, 1] - t[g, 1]
                        dz = points[j, 2] - t[g, 2]
                        if use_ws:
                            inside_ws = True
                            for ax in range(3):
                                v64 = ws_points[j, ax]
                                if not (v64 > ws_lo[g, ax] and v64 < ws_hi[g, ax]):
                                    inside_ws = False
                                    break
                            if not inside_ws:
                                continue
                        for k in range(3):
                            q[k] = (dx * R[g, 0, k] + dy * R[g, 1, k]) + dz * R[g, 2, k]
                        in_any = False
                        for b in range(nbox + 1):
                            inside = True
                            for ax in range(3):
                                v = q[ax]
                                lo = bounds[g, b, 2 * ax]
                                hi = bounds[g, b, 2 * ax + 1]
                                if not ((v >= lo) if closed[b, 2 * ax] else (v > lo)):
                                    inside = False
                                    break
                                if not ((v <= hi) if closed[b, 2 * ax + 1] else (v < hi)):
                                    inside = False
                                    break
                            if not inside:
                                continue
                            if b < nbox:
                                in_any = True
                                if first < 0 or b < first:
                                    first = b
                            elif inner_k[g] < 0 or owner[j] == inner_k[g]:
                                ni += 1
                        if in_any:
                            nc += 1
        part[g] = first
        n_coll[g] = nc
        n_inner[g] = ni


_CELL = 0.02  # metres: cell of the point grid the kernel visits (a few cells per gripper box)


def count_points_compiled(R, t, w, d, h, points, gripper: Gripper, *, ws_lo=None, ws_hi=None, owner=None,
                          inner_k=None) -> PointCounts:
    """count_points through the compiled kernel, with an optional per-grasp workspace box and inner owner.

    ws_lo/ws_hi (G, 3): only points strictly inside the grasp's box count (the evaluator's workspace crop,
    compared in float64 like the NumPy path); owner (P,) and inner_k (G,): the inner count of grasp g takes only
    the points whose owner is inner_k[g] (>= 0; -1: all points)."""
    G = len(t)
    part = np.full(G, -1, np.int8)
    n_coll = np.zeros(G, np.int32)
    n_inner = np.zeros(G, np.int32)
    if G == 0 or len(points) == 0:
        return PointCounts(part=part, n_collision=n_coll, n_inner=n_inner)
    ws_points = np.ascontiguousarray(points, np.float64)
    p32 = np.ascontiguousarray(points, np.float32)
    bounds = np.ascontiguousarray(gripper.all_bounds(w, d, h).astype(np.float32))
    # camera-frame AABB of each grasp's boxes (their union in the gripper frame, 8 corners moved out)
    ulo = bounds[..., 0::2].min(axis=1).astype(np.float64)  # (G, 3)
    uhi = bounds[..., 1::2].max(axis=1).astype(np.float64)
    corners = np.stack([np.where(np.array(bits, bool), uhi, ulo) for bits in np.ndindex(2, 2, 2)], axis=1)
    Rd = np.asarray(R, np.float64)
    world = np.einsum("gij,gcj->gci", Rd, corners) + np.asarray(t, np.float64)[:, None, :]
    margin = 1e-5  # metres, far above the float32 rounding of q = R^T (p - t)
    box_lo = world.min(axis=1) - margin
    box_hi = world.max(axis=1) + margin
    cell = _CELL
    grid_lo = column_bounds(p32)[0].astype(np.float64)
    key = np.floor((p32 - grid_lo) / cell).astype(np.int64)
    gdims = column_bounds(key)[1] + 1
    flat = (key[:, 0] * gdims[1] + key[:, 1]) * gdims[2] + key[:, 2]
    order = np.argsort(flat, kind="stable")  # the points stored cell after cell (contiguous per cell)
    cell_start = np.searchsorted(flat[order], np.arange(int(np.prod(gdims)) + 1))
    use_ws = ws_lo is not None
    if not use_ws:
        ws_lo = ws_hi = np.zeros((G, 3))
    owner = np.zeros(len(p32), np.int64) if owner is None else np.asarray(owner, np.int64)
    _count_kernel(p32[order], ws_points[order], cell_start, grid_lo, cell, gdims,
                  np.ascontiguousarray(t, np.float32), np.ascontiguousarray(R, np.float32), bounds,
                  gripper.closed_flags(), box_lo, box_hi, ulo, uhi,
                  np.ascontiguousarray(ws_lo, np.float64), np.ascontiguousarray(ws_hi, np.float64), use_ws,
                  owner[order],
                  np.full(G, -1, np.int64) if inner_k is None else np.ascontiguousarray(inner_k, np.int64),
                  part, n_coll, n_inner)
    return PointCounts(part=part, n_collision=n_coll, n_inner=n_inner)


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
    if len(t) == 0 or len(points) == 0:
        return count_points_reference(R, t, w, d, h, points, gripper, inner_points, chunk)
    owner = None if inner_points is None else np.asarray(inner_points, bool).astype(np.int64)
    inner_k = None if inner_points is None else np.ones(len(t), np.int64)
    return count_points_compiled(R, t, w, d, h, points, gripper, owner=owner, inner_k=inner_k)


def count_points_reference(R, t, w, d, h, points, gripper, inner_points=None, chunk: int = 128) -> PointCounts:
    """count_points in NumPy (chunk x local points temporaries): the reference the kernel is tested against."""
    G = len(t)
    part = np.full(G, -1, np.int8)
    n_coll = np.zeros(G, np.int32)
    n_inner = np.zeros(G, np.int32)
    if G == 0 or len(points) == 0:
        return PointCounts(part=part, n_collision=n_coll, n_inner=n_inner)
    points = np.ascontiguousarray(points, np.float32)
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
        q = _gripper_frame(p, t32[idx], R32[idx])  # (g, p, 3) gripper frame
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
    return PointCounts(part=part, n_collision=n_coll, n_inner=n_inner)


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
