"""Gripper-frame region boxes and the batched crop of scene points into inside/outside sets."""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from gtg_data.graphs.config import GraphConfig
from gtg_data.graphs.csr import ragged_arange
from gtg_data.grasp import GraspArray


def gripper_axis(px, py, pz, r0, r1, r2, c) -> np.ndarray:
    """One gripper-frame coordinate q_a = p . R[:, a] - t . R[:, a], float32, one fixed operation order.

    px, py, pz: point coordinates (n,); r0, r1, r2: R[0, a], R[1, a], R[2, a] (scalars or (n,));
    c: t . R[:, a]. The batched builder and the per-candidate reference both use this, so their
    coordinates are bit-identical.
    """
    q = px * r0
    q += py * r1
    q += pz * r2
    q -= c
    return q


def axis_offsets(t: np.ndarray, R: np.ndarray) -> np.ndarray:
    """c[:, a] = t . R[:, a] for translations t (n, 3) and rotations R (n, 3, 3), float32, fixed order."""
    t = np.asarray(t, np.float32).reshape(-1, 3)
    R = np.asarray(R, np.float32).reshape(-1, 3, 3)
    c = t[:, 0:1] * R[:, 0, :]
    c += t[:, 1:2] * R[:, 1, :]
    c += t[:, 2:3] * R[:, 2, :]
    return c


def to_gripper_frame(p: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """q = R^T (p - t) for points p (n, 3) of one grasp (R (3,3), t (3,)), float32, via gripper_axis."""
    R = np.asarray(R, np.float32)
    c = axis_offsets(t, R)[0]
    p = np.asarray(p, np.float32)
    return np.stack([gripper_axis(p[:, 0], p[:, 1], p[:, 2], R[0, a], R[1, a], R[2, a], c[a]) for a in range(3)], axis=1)


@dataclass
class RegionBoxes:
    """Per-grasp axis-aligned boxes in the gripper frame, (N, 3) lower/upper corners (float32)."""

    inner_lo: np.ndarray
    inner_hi: np.ndarray
    outer_lo: np.ndarray
    outer_hi: np.ndarray

    def take(self, idx) -> RegionBoxes:
        return RegionBoxes(self.inner_lo[idx], self.inner_hi[idx], self.outer_lo[idx], self.outer_hi[idx])


def region_boxes(grasps: GraspArray, config: GraphConfig) -> RegionBoxes:
    """Inside box x in (depth-hd, depth), |y|<w/2, |z|<h/2; outside box enlarged by the config margins."""
    w = grasps.widths.astype(np.float64) / 2
    h = grasps.heights.astype(np.float64) / 2
    d = grasps.depths.astype(np.float64)
    hd = config.hand_depth
    inner_lo = np.stack([d - hd, -w, -h], axis=1)
    inner_hi = np.stack([d, w, h], axis=1)
    ys = w + config.finger_width + config.margin_side
    zs = h + config.margin_z
    outer_lo = np.stack([d - hd - config.margin_back, -ys, -zs], axis=1)
    outer_hi = np.stack([d + config.margin_front, ys, zs], axis=1)
    # float32 like the coordinates they are compared with (one rounding for every test)
    return RegionBoxes(*(b.astype(np.float32) for b in (inner_lo, inner_hi, outer_lo, outer_hi)))


def classify_points(q: np.ndarray, boxes: RegionBoxes, g: np.ndarray | None = None):
    """Inside and outside masks of gripper-frame points q (n,3); g maps each point to its grasp's box row."""
    sel = (slice(None) if g is None else g)
    inside = np.all((q > boxes.inner_lo[sel]) & (q < boxes.inner_hi[sel]), axis=1)
    in_outer = np.all((q > boxes.outer_lo[sel]) & (q < boxes.outer_hi[sel]), axis=1)
    return inside, in_outer & ~inside


@dataclass
class CropResult:
    """Points of a chunk of grasps, flattened and sorted by (grasp, scene index): coordinates, grasp, regions."""

    q: np.ndarray  # (F, 3) float32 gripper-frame coordinates
    group: np.ndarray  # (F,) int64 grasp index within the chunk (ascending)
    inside: np.ndarray  # (F,) bool
    outside: np.ndarray  # (F,) bool


class PointIndex:
    """The scene cloud bucketed into a cubic grid (cell edge `cell`), with a radius search over the cell
    centres (Open3D's multi-threaded fixed-radius search; scipy's cKDTree as fallback).

    Crops first select the grid cells that can touch a grasp's outside box, then test only the points of
    those cells: a much tighter prefilter than a ball around the box (about 2x fewer points to test).
    """

    def __init__(self, points: np.ndarray, cell: float = 0.01):
        if not cell > 0:
            raise ValueError(f"PointIndex: cell must be > 0, got {cell}")
        self.points = np.ascontiguousarray(points, np.float32)
        self.planes = [np.ascontiguousarray(self.points[:, i]) for i in range(3)]  # fast 1-D gathers
        self.cell = float(cell)
        ijk = np.floor(self.points.astype(np.float64) / self.cell).astype(np.int64)
        ijk -= ijk.min(0) if len(ijk) else 0
        dims = ijk.max(0) + 1 if len(ijk) else np.ones(3, np.int64)
        key = (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]
        self.perm = np.argsort(key, kind="stable")  # scene indices grouped by cell, ascending within a cell
        ukey, first, counts = np.unique(key[self.perm], return_index=True, return_counts=True)
        self.cell_start = first.astype(np.int64)
        self.cell_count = counts.astype(np.int64)
        cell_ijk = ijk[self.perm[first]]
        base = np.floor(self.points.astype(np.float64).min(0) / self.cell) if len(ijk) else np.zeros(3)
        self.cell_centres = ((cell_ijk + base + 0.5) * self.cell).astype(np.float64)
        self._radius = None
        try:
            import open3d as o3d

            self._o3d = o3d
            self._nns = o3d.core.nns.NearestNeighborSearch(o3d.core.Tensor(self.cell_centres.astype(np.float32)))
        except (ImportError, OSError, RuntimeError):  # pragma: no cover - open3d is a dependency
            self._o3d = None
            self._tree = cKDTree(self.cell_centres)

    def ball(self, centres: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
        """(group, cell) of every grid cell whose centre is within radius of each centre; groups ascending."""
        if self._o3d is None:  # pragma: no cover
            lists = self._tree.query_ball_point(centres, radius)
            counts = np.fromiter(map(len, lists), dtype=np.int64, count=len(lists))
            flat = np.fromiter(itertools.chain.from_iterable(lists), dtype=np.int64, count=int(counts.sum()))
        else:
            if self._radius is None or radius > self._radius:
                self._radius = float(radius)
                self._nns.fixed_radius_index(self._radius)
            idx, _dist, splits = self._nns.fixed_radius_search(
                self._o3d.core.Tensor(np.ascontiguousarray(centres, np.float32)), float(radius), sort=False)
            flat = idx.numpy().astype(np.int64)
            counts = np.diff(splits.numpy().astype(np.int64))
        return np.repeat(np.arange(len(centres), dtype=np.int64), counts), flat


def _candidate_points(index: PointIndex, R64: np.ndarray, centre: np.ndarray, half: np.ndarray):
    """(group, scene index) of the points of every grid cell that may overlap each grasp's outside box.

    A cell (cube of edge h, centre c) spans at most (h/2) * sum_i |R[i, a]| around q_a(c) along gripper
    axis a, so a cell whose centre's box-relative coordinates exceed half + that span on some axis holds
    no point of the box. A relative slack (and the ball radius bound) covers float rounding.
    """
    h = index.cell
    radius = float(np.linalg.norm(half, axis=1).max() + h * np.sqrt(3) / 2) * (1 + 1e-5) + 1e-6
    group, cell = index.ball(centre, radius)
    rel = index.cell_centres[cell] - centre[group]  # (pairs, 3) float64
    ok = np.ones(len(cell), bool)
    for axis in range(3):
        ra = R64[:, :, axis]  # (G, 3): column a of each rotation
        qa = rel[:, 0] * ra[group, 0] + rel[:, 1] * ra[group, 1] + rel[:, 2] * ra[group, 2]
        span = (h / 2) * np.abs(ra).sum(1)
        ok &= np.abs(qa) <= (half[:, axis] + span)[group] * (1 + 1e-5) + 1e-6
    group, cell = group[ok], cell[ok]
    counts = index.cell_count[cell]
    rows = ragged_arange(index.cell_start[cell], counts)
    return np.repeat(group, counts), index.perm[rows]


def crop_regions(index: PointIndex, grasps: GraspArray, config: GraphConfig) -> CropResult:
    """Grid-cell prefilter around each grasp's outside box, then vectorised box tests in the gripper frame.

    The prefilter keeps every point of the box (see _candidate_points). The gripper-frame coordinates
    are computed one axis at a time and candidates outside the slab are dropped before the next axis.
    Survivors are sorted by (grasp, scene index), which makes ties independent of the search.
    """
    boxes = region_boxes(grasps, config)
    R = grasps.rotations.astype(np.float32)
    t = grasps.translations.astype(np.float32)
    c = axis_offsets(t, R)  # t . R[:, a] per grasp
    centre_local = (boxes.outer_lo.astype(np.float64) + boxes.outer_hi) / 2
    half = (boxes.outer_hi.astype(np.float64) - boxes.outer_lo) / 2
    R64 = R.astype(np.float64)
    centre = t.astype(np.float64) + np.einsum("nij,nj->ni", R64, centre_local)
    group, flat = _candidate_points(index, R64, centre, half)
    px, py, pz = (plane[flat] for plane in index.planes)
    lo, hi = boxes.outer_lo, boxes.outer_hi
    q = []
    # one axis at a time, thinnest slab first (z: height, then x: approach, then y: closing); points outside
    # a slab are dropped before the next axis, so later axes see a fraction of the candidates
    for axis in (2, 0, 1):
        table = np.stack([R[:, 0, axis], R[:, 1, axis], R[:, 2, axis], c[:, axis], lo[:, axis], hi[:, axis]])
        rep = table[:, group]  # per-point copies of the grasp's scalars, one gather
        qa = gripper_axis(px, py, pz, *rep[:4])
        ok = (qa > rep[4]) & (qa < rep[5])
        q = [x[ok] for x in q] + [qa[ok]]
        group, flat, px, py, pz = group[ok], flat[ok], px[ok], py[ok], pz[ok]
    q = np.stack([q[1], q[2], q[0]], axis=1)  # back to (x, y, z)
    npts = len(index.points)
    key_type = np.int32 if len(grasps) * npts < 2**31 else np.int64
    order = np.argsort(group.astype(key_type) * key_type(npts) + flat.astype(key_type))
    group, q = group[order], q[order]
    # every survivor is in the outside box; the inside test uses per-grasp bounds gathered per point
    inside = np.ones(len(q), bool)
    for axis in range(3):
        inside &= q[:, axis] > boxes.inner_lo[group, axis]
        inside &= q[:, axis] < boxes.inner_hi[group, axis]
    return CropResult(q, group, inside, ~inside)
