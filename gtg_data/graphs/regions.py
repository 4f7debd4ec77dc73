"""Gripper-frame region boxes and the batched crop of scene points into inside/outside sets."""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from gtg_data.graphs.config import GraphConfig
from gtg_data.grasp import GraspArray


def gripper_axis(p: np.ndarray, r: np.ndarray, c) -> np.ndarray:
    """One gripper-frame coordinate q_a = p . R[:, a] - t . R[:, a] of points p (n, 3), float32.

    r (3,) or (n, 3) is the column R[:, a], c the matching t . R[:, a]. One fixed operation order, so
    the batched builder and the per-candidate reference give bit-identical coordinates.
    """
    r = np.asarray(r, np.float32)
    if r.ndim == 1:
        r = r[None, :]
    q = p[:, 0] * r[:, 0]
    q += p[:, 1] * r[:, 1]
    q += p[:, 2] * r[:, 2]
    q -= c
    return q


def to_gripper_frame(p: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """q = R^T (p - t) for points p (n, 3) of one grasp (R (3,3), t (3,)), float32, via gripper_axis."""
    R = np.asarray(R, np.float32)
    c = (np.asarray(t, np.float32) @ R).astype(np.float32)
    return np.stack([gripper_axis(p, R[:, a], c[a]) for a in range(3)], axis=1)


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
    """Radius search over the scene cloud: Open3D's multi-threaded fixed-radius search returning flat
    arrays (about 3x faster than scipy's cKDTree, which builds Python lists), cKDTree as fallback."""

    def __init__(self, points: np.ndarray):
        self.points = np.ascontiguousarray(points, np.float32)
        self._radius = None
        try:
            import open3d as o3d

            self._o3d = o3d
            self._nns = o3d.core.nns.NearestNeighborSearch(o3d.core.Tensor(self.points))
        except (ImportError, OSError, RuntimeError):  # pragma: no cover - open3d is a dependency
            self._o3d = None
            self._tree = cKDTree(self.points)

    def ball(self, centres: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
        """(group, index) of every scene point within radius of each centre; groups ascending, any order within."""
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


def crop_regions(index: PointIndex, grasps: GraspArray, config: GraphConfig) -> CropResult:
    """Radius search around each grasp's outside box, then vectorised box tests in the gripper frame.

    The ball (centre of the outside box, radius the largest half diagonal in the chunk) contains every
    box, so no point of either region is lost. The gripper-frame coordinates are computed one axis at a
    time and candidates outside the slab are dropped before the next axis (most of the ball is not in
    the box). Survivors are sorted by (grasp, scene index), which makes ties independent of the search.
    """
    boxes = region_boxes(grasps, config)
    R = grasps.rotations.astype(np.float32)
    t = grasps.translations.astype(np.float32)
    c = np.einsum("ni,nia->na", t, R).astype(np.float32)  # t . R[:, a] per grasp
    centre_local = (boxes.outer_lo.astype(np.float64) + boxes.outer_hi) / 2
    half = (boxes.outer_hi.astype(np.float64) - boxes.outer_lo) / 2
    radius = float(np.linalg.norm(half, axis=1).max()) * (1 + 1e-5) + 1e-6  # slack for float32 rounding
    centre = t.astype(np.float64) + np.einsum("nij,nj->ni", R.astype(np.float64), centre_local)
    group, flat = index.ball(centre, radius)
    pf = index.points[flat]
    lo, hi = boxes.outer_lo, boxes.outer_hi
    q = []
    for axis in range(3):  # one axis at a time; points outside the slab are dropped before the next axis
        counts = np.bincount(group, minlength=len(grasps))
        qa = gripper_axis(pf, np.repeat(R[:, :, axis], counts, axis=0), np.repeat(c[:, axis], counts))
        ok = (qa > np.repeat(lo[:, axis], counts)) & (qa < np.repeat(hi[:, axis], counts))
        q = [x[ok] for x in q] + [qa[ok]]
        group, flat, pf = group[ok], flat[ok], pf[ok]
    q = np.stack(q, axis=1)
    order = np.argsort(group * len(index.points) + flat, kind="stable")
    group, q = group[order], q[order]
    inside, outside = classify_points(q, boxes, group)
    return CropResult(q, group, inside, outside)
