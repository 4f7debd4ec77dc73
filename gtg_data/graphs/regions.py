"""Gripper-frame region boxes and the batched crop of scene points into inside/outside sets."""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from gtg_data.graphs.config import GraphConfig
from gtg_data.grasp import GraspArray


def to_gripper_frame(d: np.ndarray, R: np.ndarray) -> np.ndarray:
    """q = R^T d for offsets d (n,3) and rotations R (n,3,3) or (3,3), float64, one fixed summation order.

    Written out term by term so the batched builder and the per-candidate reference produce
    bit-identical coordinates.
    """
    if R.ndim == 2:
        R = R[None]
    return d[:, 0:1] * R[:, 0, :] + d[:, 1:2] * R[:, 1, :] + d[:, 2:3] * R[:, 2, :]


@dataclass
class RegionBoxes:
    """Per-grasp axis-aligned boxes in the gripper frame, (N, 3) lower/upper corners (float64)."""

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
    return RegionBoxes(inner_lo, inner_hi, outer_lo, outer_hi)


def classify_points(q: np.ndarray, boxes: RegionBoxes, g: np.ndarray | None = None):
    """Inside and outside masks of gripper-frame points q (n,3); g maps each point to its grasp's box row."""
    sel = (slice(None) if g is None else g)
    inside = np.all((q > boxes.inner_lo[sel]) & (q < boxes.inner_hi[sel]), axis=1)
    in_outer = np.all((q > boxes.outer_lo[sel]) & (q < boxes.outer_hi[sel]), axis=1)
    return inside, in_outer & ~inside


@dataclass
class CropResult:
    """Points of a chunk of grasps, flattened and sorted by grasp: coordinates, grasp of each, region masks."""

    q: np.ndarray  # (F, 3) float32 gripper-frame coordinates
    group: np.ndarray  # (F,) int64 grasp index within the chunk (ascending)
    inside: np.ndarray  # (F,) bool
    outside: np.ndarray  # (F,) bool


def crop_regions(tree: cKDTree, points: np.ndarray, grasps: GraspArray, config: GraphConfig) -> CropResult:
    """KD-tree ball query around each grasp's outside box, then vectorised box tests in the gripper frame.

    The ball (centre of the outside box, radius its half diagonal) contains the whole box, so no
    point of either region is lost; points keep ascending scene-index order within each grasp.
    """
    boxes = region_boxes(grasps, config)
    R = grasps.rotations.astype(np.float64)
    t = grasps.translations.astype(np.float64)
    centre_local = (boxes.outer_lo + boxes.outer_hi) / 2
    radius = np.linalg.norm((boxes.outer_hi - boxes.outer_lo) / 2, axis=1) * (1 + 1e-9) + 1e-9
    centre = t + np.einsum("nij,nj->ni", R, centre_local)
    lists = tree.query_ball_point(centre, radius, return_sorted=True)
    counts = np.fromiter(map(len, lists), dtype=np.int64, count=len(lists))
    flat = np.fromiter(itertools.chain.from_iterable(lists), dtype=np.int64, count=int(counts.sum()))
    group = np.repeat(np.arange(len(grasps), dtype=np.int64), counts)
    q = to_gripper_frame(points[flat].astype(np.float64) - t[group], R[group])
    inside, outside = classify_points(q, boxes, group)
    keep = inside | outside
    return CropResult(q[keep].astype(np.float32), group[keep], inside[keep], outside[keep])
