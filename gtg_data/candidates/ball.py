"""Radius neighbours of query points through a uniform cell grid (compiled): ``cKDTree.query_ball_point``'s lists.

The cloud is bucketed once into cubic cells of side `cell` (sorted by linear cell key); a query's
neighbours then lie in the 27 cells around its own when `cell` >= the radius. :func:`ball_lists` returns,
for every query, the indices of the points with ``(dx^2 + dy^2) + dz^2 <= radius^2`` in increasing index
order: the set and order of SciPy's ``cKDTree.query_ball_point`` for several points (its p = 2 distance is
that sum of squares, compared with radius^2), which the tests check.
"""

from __future__ import annotations

import numpy as np

from gtg_data.geometry import column_bounds
from gtg_data.jit import parallel_kernel, prange


def cell_grid(pts: np.ndarray, cell: float):
    """Points bucketed in cubic cells of side `cell`: (order, unique cell keys, CSR starts, cell ijk, dims).

    `order` sorts the points by cell key; the cell ijk carry one empty layer each side (so a neighbour
    cell index never wraps), and the key of (i, j, k) is ``(i * dims[1] + j) * dims[2] + k``.
    """
    lo = column_bounds(pts)[0]
    ijk = np.floor((pts - lo) / cell).astype(np.int64)
    dims = column_bounds(ijk)[1] + 3
    ijk += 1
    key = (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]
    order = np.argsort(key, kind="stable")
    sk = key[order]
    first = np.flatnonzero(np.r_[True, sk[1:] != sk[:-1]])
    cell_start = np.r_[first, len(sk)].astype(np.int64)
    return order.astype(np.int64), sk[first], cell_start, ijk, dims.astype(np.int64)


def ball_lists(points: np.ndarray, queries: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """(flat indices, CSR pointer): the points within `radius` of each query, in increasing index order."""
    pts = np.ascontiguousarray(points, np.float64)
    q = np.ascontiguousarray(queries, np.float64).reshape(-1, 3)
    radius = float(radius)
    if len(pts) == 0 or len(q) == 0:
        return np.zeros(0, np.int64), np.zeros(len(q) + 1, np.int64)
    order, keys, start, _, dims = cell_grid(pts, radius)
    lo = column_bounds(pts)[0]
    qijk = np.floor((q - lo) / radius)
    # queries far outside the cloud: clamp into the padded grid (their cells are empty, nothing is found)
    qijk = np.clip(qijk, -1, dims - 2).astype(np.int64) + 1
    return _ball_kernel(np.ascontiguousarray(pts[order]), order, keys, start, dims, q, qijk, radius * radius)


@parallel_kernel
def _ball_kernel(spts, order, keys, start, dims, q, qijk, r2):
    n = q.shape[0]
    counts = np.zeros(n, np.int64)
    for pass_ in range(2):  # count, then fill
        if pass_ == 1:
            ptr = np.zeros(n + 1, np.int64)
            for i in range(n):
                ptr[i + 1] = ptr[i] + counts[i]
            flat = np.empty(ptr[n], np.int64)
        else:
            ptr = np.zeros(1, np.int64)
            flat = np.empty(0, np.int64)
        for i in prange(n):
            qx, qy, qz = q[i, 0], q[i, 1], q[i, 2]
            ci, cj, ck = qijk[i, 0], qijk[i, 1], qijk[i, 2]
            c = 0
            for di in range(-1, 2):
                for dj in range(-1, 2):
                    base = ((ci + di) * dims[1] + (cj + dj)) * dims[2] + ck
                    c0 = np.searchsorted(keys, base - 1)
                    c1 = np.searchsorted(keys, base + 2)
                    for t in range(start[c0], start[c1]):
                        dx = qx - spts[t, 0]
                        dy = qy - spts[t, 1]
                        dz = qz - spts[t, 2]
                        if (dx * dx + dy * dy) + dz * dz <= r2:
                            if pass_ == 1:
                                flat[ptr[i] + c] = order[t]
                            c += 1
            if pass_ == 0:
                counts[i] = c
            else:
                flat[ptr[i]:ptr[i + 1]].sort()
    return flat, ptr
