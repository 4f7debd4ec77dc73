"""Cropped hand neighbourhoods for the batched GPG search (private helper of gpg.py).

GPG's hand search looks at the points within R_hand (0.11 m) of a sample and keeps those in the slab
|q_z| < hand_height about the sample's curvature axis (gpg.md §5). The slab keeps about a quarter of
the sphere, so instead of listing the whole sphere with a KD-tree (Python lists, converted to arrays)
the cloud is bucketed once into small cells and each chunk of samples is first tested against the
cells' bounding boxes: a cell is kept only if its box can reach both the sphere and the slab. The
exact per-point tests then run on the points of the kept cells only, in numpy.

The box tests are conservative (a margin far above the rounding error), and the exact tests are the
same ones GPG and the KD-tree apply (squared distance <= R^2, strict |q_z| < hh), so the result is
exactly the cropped KD-tree neighbourhood.
"""

from __future__ import annotations

import numpy as np

from gtg_data.geometry import column_bounds

# Slack of the conservative float32 box tests, in metres, or 1e-6 of the cloud's extent if larger: far
# above their rounding error (float32 relative coordinates: ~1e-7 of the extent).
_BOX_MARGIN = 1e-4
# Most (samples x cells) entries of one dense box test (float32 temporaries of 16 MB each).
_DENSE_BUDGET = 1 << 22


class CellGrid:
    """The cloud sorted into cubic cells, with each non-empty cell's range and tight bounding box."""

    def __init__(self, points: np.ndarray, normals: np.ndarray, cell: float):
        lo, hi = column_bounds(points)
        ijk = np.floor((points - lo) / cell).astype(np.int64)
        dims = column_bounds(ijk)[1] + 1
        key = (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]
        self.order = np.argsort(key, kind="stable")  # sorted position -> original point index
        self.inverse = np.empty_like(self.order)  # original point index -> sorted position
        self.inverse[self.order] = np.arange(len(self.order))
        key = key[self.order]
        self.points = np.ascontiguousarray(points[self.order])
        self.normals = np.ascontiguousarray(normals[self.order])
        self.xyz = [np.ascontiguousarray(self.points[:, i]) for i in range(3)]  # columns gather faster
        first = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
        self.start = first
        self.count = np.diff(np.r_[first, len(key)])
        bmin = np.minimum.reduceat(self.points, first, axis=0)
        bmax = np.maximum.reduceat(self.points, first, axis=0)
        # float64 boxes (centre, half extent) for the compiled search's own conservative cell tests
        self.box_c64 = np.ascontiguousarray((bmin + bmax) / 2)
        self.box_h64 = np.ascontiguousarray((bmax - bmin) / 2)
        # float32 copies for the dense box tests (coordinates relative to the cloud's corner keep them small)
        self.lo = lo
        self.margin = max(_BOX_MARGIN, 1e-6 * float(np.max(hi - lo)))
        self.box_c32 = np.ascontiguousarray(((bmin + bmax) / 2 - lo).T, dtype=np.float32)
        self.box_h32 = np.ascontiguousarray(((bmax - bmin) / 2).T, dtype=np.float32)
        self.box_r32 = np.linalg.norm(self.box_h32, axis=0)

    def candidate_cells(self, centres: np.ndarray, axes: np.ndarray, radius: float, half_height: float):
        """(sample, cell) pairs, sample-major, whose cell box may hold points of the sphere and slab.

        A dense (samples, cells) test in float32 with a margin that covers its rounding; plain
        element-wise arithmetic (inner dimension 3) rather than BLAS, whose threads stall on a busy machine.
        """
        n_cells = len(self.start)
        block = max(1, _DENSE_BUDGET // max(n_cells, 1))  # bounds the (samples, cells) temporaries
        if len(centres) > block:
            parts = [self.candidate_cells(centres[i:i + block], axes[i:i + block], radius, half_height)
                     for i in range(0, len(centres), block)]
            return (np.concatenate([p[0] + i for p, i in zip(parts, range(0, len(centres), block))]),
                    np.concatenate([p[1] for p in parts]))
        f = np.float32
        bx, by, bz = self.box_c32
        hx, hy, hz = self.box_h32
        c = (centres - self.lo).astype(f)
        a = axes.astype(f)
        dx = bx[None, :] - c[:, 0:1]
        dy = by[None, :] - c[:, 1:2]
        dz = bz[None, :] - c[:, 2:3]
        # sphere: |b - c| <= radius + box radius
        reach = (self.box_r32 + f(radius + self.margin)) ** 2
        ok = dx * dx + dy * dy + dz * dz <= reach[None, :]
        # slab: the box's projection on the axis, |(b - c).a| <= hh + sum_i half_i |a_i|
        proj = np.abs(dx * a[:, 0:1] + dy * a[:, 1:2] + dz * a[:, 2:3])
        aa = np.abs(a)
        ok &= proj <= hx[None, :] * aa[:, 0:1] + hy[None, :] * aa[:, 1:2] + hz[None, :] * aa[:, 2:3] \
            + f(half_height + self.margin)
        return np.nonzero(ok)

    def crop(self, centres: np.ndarray, axes: np.ndarray, radius: float, half_height: float):
        """Points of each sample's sphere (|d|^2 <= R^2) with |d.axis| < hh, grouped by sample.

        Returns (pos, seg, dx, dy, dz, qa): sorted-cloud positions, sample index per point
        (non-decreasing), the offsets d = point - centre by component and their axis coordinates d.axis.
        """
        s_idx, c_idx = self.candidate_cells(centres, axes, radius, half_height)
        cnt = self.count[c_idx]
        total = int(cnt.sum())
        ends = np.cumsum(cnt)
        pos = np.arange(total, dtype=np.int64) + np.repeat(self.start[c_idx] - (ends - cnt), cnt)
        seg = np.repeat(s_idx, cnt)
        d = [self.xyz[i][pos] - np.repeat(centres[s_idx, i], cnt) for i in range(3)]
        qa = d[0] * np.repeat(axes[s_idx, 0], cnt)
        qa += d[1] * np.repeat(axes[s_idx, 1], cnt)
        qa += d[2] * np.repeat(axes[s_idx, 2], cnt)
        keep = np.flatnonzero(np.abs(qa) < half_height)
        d = [v[keep] for v in d]
        # the KD-tree's own test: sum of squared differences <= R^2
        inside = (d[0] * d[0] + d[1] * d[1]) + d[2] * d[2] <= radius * radius
        keep = keep[inside]
        return (pos[keep], seg[keep], d[0][inside], d[1][inside], d[2][inside], qa[keep])
