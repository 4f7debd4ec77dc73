"""Gripper-frame region boxes and the batched crop of scene points into inside/outside sets."""

from __future__ import annotations

import itertools
import threading
from dataclasses import dataclass

import numpy as np

from gtg_data.geometry import column_bounds
from gtg_data.graphs.config import GraphConfig
from gtg_data.graphs.csr import ragged_arange
from gtg_data.grasp import GraspArray
from gtg_data.open3d_import import load_open3d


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


@dataclass(frozen=True, kw_only=True)
class RegionBoxes:
    """Per-grasp axis-aligned boxes in the gripper frame, (N, 3) lower/upper corners (float32)."""

    inner_lo: np.ndarray
    inner_hi: np.ndarray
    outer_lo: np.ndarray
    outer_hi: np.ndarray

    def take(self, idx) -> RegionBoxes:
        return RegionBoxes(inner_lo=self.inner_lo[idx], inner_hi=self.inner_hi[idx], outer_lo=self.outer_lo[idx],
                           outer_hi=self.outer_hi[idx])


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
    return RegionBoxes(inner_lo=inner_lo.astype(np.float32), inner_hi=inner_hi.astype(np.float32),
                       outer_lo=outer_lo.astype(np.float32), outer_hi=outer_hi.astype(np.float32))


def classify_points(q: np.ndarray, boxes: RegionBoxes, g: np.ndarray | None = None):
    """Inside and outside masks of gripper-frame points q (n,3); g maps each point to its grasp's box row."""
    sel = (slice(None) if g is None else g)
    inside = np.all((q > boxes.inner_lo[sel]) & (q < boxes.inner_hi[sel]), axis=1)
    in_outer = np.all((q > boxes.outer_lo[sel]) & (q < boxes.outer_hi[sel]), axis=1)
    return inside, in_outer & ~inside


@dataclass(frozen=True, kw_only=True)
class CropResult:
    """Points of a chunk of grasps, flattened and sorted by (grasp, scene index): coordinates, grasp, regions."""

    planes: np.ndarray  # (3, F) float32 gripper-frame coordinates x, y, z
    group: np.ndarray  # (F,) int64 grasp index within the chunk (ascending)
    inside: np.ndarray  # (F,) bool
    outside: np.ndarray  # (F,) bool
    starts: np.ndarray | None = None  # (G + 1,) int64 first survivor of each grasp (None: not computed)

    @property
    def q(self) -> np.ndarray:
        """(F, 3) view of the coordinates."""
        return self.planes.T


class PointIndex:
    """The scene cloud bucketed into a cubic grid (cell edge `cell`), with a radius search over the cell
    centres (Open3D's multi-threaded fixed-radius search; scipy's cKDTree as fallback).

    Crops first select the grid cells that can touch a grasp's outside box, then test only the points of
    those cells: a much tighter prefilter than a ball around the box (about 2x fewer points to test).
    Each cell's points are stored as rows of `slots` scene indices (a cell with more points takes
    several rows; short rows are padded with index P, a NaN point that fails every box test), so a
    crop handles (grasp, row) pairs as dense (pairs, slots) blocks with per-pair grasp values
    broadcast along the row instead of repeated per point.
    """

    def __init__(self, points: np.ndarray, *, cell: float = 0.01, slots: int = 8):
        if not cell > 0:
            raise ValueError(f"PointIndex: cell must be > 0, got {cell}")
        if slots < 1:
            raise ValueError(f"PointIndex: slots must be >= 1, got {slots}")
        self.points = np.ascontiguousarray(points, np.float32)
        npts = len(self.points)
        # coordinate planes with one extra NaN point (index P) for the padding slots
        self.planes = [np.append(self.points[:, i], np.float32(np.nan)) for i in range(3)]
        self.cell = float(cell)
        p64 = self.points.astype(np.float64)
        p_lo, p_hi = column_bounds(p64) if npts else (np.zeros(3), np.zeros(3))
        # largest coordinate magnitude (rounding slack)
        self.extent = float(max(np.abs(p_lo).max(), np.abs(p_hi).max(), 0.0))
        base = np.floor(p_lo / self.cell) if npts else np.zeros(3)
        ijk = np.floor(p64 / self.cell).astype(np.int64) - base.astype(np.int64)
        dims = column_bounds(ijk)[1] + 1 if npts else np.ones(3, np.int64)
        key = (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]
        perm = np.argsort(key, kind="stable")  # scene indices grouped by cell, ascending within a cell
        _, first, counts = np.unique(key[perm], return_index=True, return_counts=True)
        cell_ijk = ijk[perm[first]]
        self.cell_centres = ((cell_ijk + base + 0.5) * self.cell).astype(np.float64)
        self.cell_planes = [np.ascontiguousarray(self.cell_centres[:, i]) for i in range(3)]
        # rows of `slots` points per cell
        nrows = -(-counts // slots)
        self.row_start = np.cumsum(nrows) - nrows  # first row of each cell
        self.row_count = nrows
        row_cell = np.repeat(np.arange(len(counts)), nrows)
        row_first = first[row_cell] + (np.arange(len(row_cell)) - self.row_start[row_cell]) * slots
        pos = row_first[:, None] + np.arange(slots)[None, :]
        in_cell = pos < (first + counts)[row_cell][:, None]
        rows = np.where(in_cell, perm[np.minimum(pos, max(npts - 1, 0))], npts)
        self.slots = slots
        self.rows_flat = rows.reshape(-1)  # (row, slot) -> scene index (P for padding)
        # coordinates of slot j of every row, per axis: crops gather these by row (good locality)
        # (rows, slots, 3) coordinates of every row's points, row-major: what the compiled crop reads
        self.row_xyz = np.ascontiguousarray(np.stack([self.planes[i][rows] for i in range(3)], axis=-1))
        self._row_coords = None
        self._radius = None
        self._lock = threading.Lock()  # one search at a time (build_graphs may crop chunks in threads)
        try:
            o3d = load_open3d()

            self._o3d = o3d
            self._nns = o3d.core.nns.NearestNeighborSearch(o3d.core.Tensor(self.cell_centres.astype(np.float32)))
        except (ImportError, OSError, RuntimeError):  # pragma: no cover - open3d is a dependency
            self._o3d = None
            from scipy.spatial import cKDTree

            self._tree = cKDTree(self.cell_centres)

    @property
    def row_coords(self) -> list[list[np.ndarray]]:
        """Coordinates of slot j of every row, per axis ([axis][slot] -> (rows,)): the NumPy crop's layout."""
        if self._row_coords is None:
            self._row_coords = [[np.ascontiguousarray(self.row_xyz[:, j, i]) for j in range(self.slots)]
                                for i in range(3)]
        return self._row_coords

    @property
    def num_points(self) -> int:
        return len(self.points)

    def ball(self, centres: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
        """(group, cell) of every grid cell whose centre is within radius of each centre; groups ascending."""
        with self._lock:
            return self._ball(centres, radius)

    def _ball(self, centres: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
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


def _prefilter_radius_bounds(index: PointIndex, R: np.ndarray, centre: np.ndarray, half: np.ndarray):
    """Ball radius, per-grasp per-axis bounds (G, 3) float64 of _candidate_rows' cell test."""
    h = index.cell
    # absolute slack grows with the coordinates' magnitude (float32 rounding of far-away scenes)
    slack = 1e-6 * max(1.0, float(np.abs(centre).max(initial=0.0)), index.extent)
    radius = float(np.linalg.norm(half, axis=1).max() + h * np.sqrt(3) / 2) * (1 + 1e-5) + slack
    bound = np.stack([(half[:, axis] + (h / 2) * np.abs(R[:, :, axis]).sum(1)) * (1 + 1e-5) + slack
                      for axis in range(3)], axis=1)
    return radius, bound


def _candidate_rows(index: PointIndex, R: np.ndarray, centre: np.ndarray, half: np.ndarray, *, compiled: bool = True):
    """(group, row) of every cell row (see PointIndex) of a cell that may overlap each grasp's outside box.

    A cell (cube of edge h, centre c) spans at most (h/2) * sum_i |R[i, a]| around q_a(c) along gripper
    axis a, so a cell whose centre's box-relative coordinates exceed half + that span on some axis holds
    no point of the box. A relative slack (and the ball radius bound) covers float rounding. Groups come
    out ascending. The test and the row expansion run compiled (kernels.candidate_rows_kernel) unless
    `compiled=False` (the NumPy form, same float64 operations, same rows).
    """
    radius, bound = _prefilter_radius_bounds(index, R, centre, half)
    group, cell = index.ball(centre, radius)
    if compiled:
        from gtg_data.graphs.kernels import candidate_rows_kernel

        return candidate_rows_kernel(group, cell, index.cell_centres, np.ascontiguousarray(centre, np.float64),
                                     np.ascontiguousarray(R, np.float64), bound, index.row_start, index.row_count)
    per = np.bincount(group, minlength=len(R))
    rel = [np.take(index.cell_planes[i], cell) - np.repeat(centre[:, i], per) for i in range(3)]
    ok = np.ones(len(cell), bool)
    for axis in range(3):
        ra = R[:, :, axis]  # (G, 3): column a of each rotation
        qa = rel[0] * np.repeat(ra[:, 0], per)
        qa += rel[1] * np.repeat(ra[:, 1], per)
        qa += rel[2] * np.repeat(ra[:, 2], per)
        ok &= np.abs(qa) <= np.repeat(bound[:, axis], per)
    group, cell = group[ok], cell[ok]
    nrows = np.take(index.row_count, cell)
    return np.repeat(group, nrows), ragged_arange(np.take(index.row_start, cell), nrows)


def _crop_setup(index: PointIndex, grasps: GraspArray, config: GraphConfig, *, compiled: bool = True):
    """Boxes, float32 rotations and axis offsets of the grasps, and their prefiltered (group, row) pairs."""
    boxes = region_boxes(grasps, config)
    R = grasps.rotations.astype(np.float32)
    t = grasps.translations.astype(np.float32)
    c = axis_offsets(t, R)  # t . R[:, a] per grasp
    centre_local = (boxes.outer_lo.astype(np.float64) + boxes.outer_hi) / 2
    half = (boxes.outer_hi.astype(np.float64) - boxes.outer_lo) / 2
    R64 = R.astype(np.float64)
    centre = t.astype(np.float64) + np.einsum("nij,nj->ni", R64, centre_local)
    group, row = _candidate_rows(index, R64, centre, half, compiled=compiled)
    return boxes, R, c, group, row


def crop_regions(index: PointIndex, grasps: GraspArray, config: GraphConfig) -> CropResult:
    """Grid-cell prefilter around each grasp's outside box, then the gripper-frame box tests (compiled).

    The prefilter keeps every point of the box (see _candidate_rows); the compiled pass computes the three
    gripper-frame coordinates of each candidate point in gripper_axis's float32 order, keeps those in the
    outside box and orders each grasp's survivors by scene index, which makes ties independent of the
    search. Bit-identical to crop_regions_reference.
    """
    from gtg_data.graphs.kernels import crop_kernel

    boxes, R, c, group, row = _crop_setup(index, grasps, config)
    planes, grp, inside, starts = crop_kernel(
        group, row, index.row_xyz, np.ascontiguousarray(R), np.ascontiguousarray(c), boxes.outer_lo, boxes.outer_hi,
        boxes.inner_lo, boxes.inner_hi, index.rows_flat, len(grasps))
    return CropResult(planes=planes, group=grp, inside=inside, outside=~inside, starts=starts)


def crop_regions_reference(index: PointIndex, grasps: GraspArray, config: GraphConfig) -> CropResult:
    """crop_regions in NumPy (the reference the compiled crop is tested against): vectorised box tests.

    The gripper-frame coordinates of every candidate are computed on dense (pairs, slots) blocks with the
    grasp's values broadcast per pair, then one compaction and a sort by (grasp, scene index).
    """
    boxes, R, c, group, row = _crop_setup(index, grasps, config, compiled=False)
    # (slots, pairs) blocks: the inner (contiguous) axis runs over pairs, so per-pair grasp values
    # broadcast along rows of full length (a short inner axis would make numpy's loops overhead-bound)
    px, py, pz = (np.stack([np.take(r, row) for r in axis_rows]) for axis_rows in index.row_coords)

    def per_pair(v):
        return np.take(np.ascontiguousarray(v), group)

    q = []
    ok = np.ones(px.shape, bool)
    inside = np.ones(px.shape, bool)
    for axis in range(3):
        qa = gripper_axis(px, py, pz, *(per_pair(v) for v in (R[:, 0, axis], R[:, 1, axis], R[:, 2, axis], c[:, axis])))
        ok &= qa > per_pair(boxes.outer_lo[:, axis])
        ok &= qa < per_pair(boxes.outer_hi[:, axis])
        inside &= qa > per_pair(boxes.inner_lo[:, axis])
        inside &= qa < per_pair(boxes.inner_hi[:, axis])
        q.append(qa.reshape(-1))
    keep = np.flatnonzero(ok.reshape(-1))
    pair = keep % max(len(row), 1)
    flat = np.take(index.rows_flat, np.take(row, pair) * index.slots + keep // max(len(row), 1))
    group = np.take(group, pair)
    npts = index.num_points
    key_type = np.int32 if len(grasps) * (npts + 1) < 2**31 else np.int64
    order = np.argsort(group.astype(key_type) * key_type(npts + 1) + flat.astype(key_type))
    keep = keep[order]
    planes = np.stack([np.take(qa, keep) for qa in q])
    inside = np.take(inside.reshape(-1), keep)  # every survivor is in the outside box
    return CropResult(planes=planes, group=group[order], inside=inside, outside=~inside)
