"""Checks of one object's dense-label arrays and their expansion into 6-DoF grasps (graspnet.md §a.6, §b.4)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gtg_data.errors import GraspNetFormatError
from gtg_data.grasp import GraspArray
from gtg_data.graspnet.approach_views import (
    NUM_ANGLES,
    NUM_DEPTHS,
    NUM_VIEWS,
    dense_to_grasps,
    fibonacci_views,
)

DENSE_SHAPE = (NUM_VIEWS, NUM_ANGLES, NUM_DEPTHS)


def check_score_shapes(scores: np.ndarray, collision: np.ndarray, *, label_path, collision_path) -> int:
    """Np of an object whose scores (Np,300,12,4) and scene collision mask agree; GraspNetFormatError otherwise."""
    scores_shape, coll_shape = tuple(np.shape(scores)), tuple(np.shape(collision))
    if len(scores_shape) != 4 or scores_shape[1:] != DENSE_SHAPE:
        raise GraspNetFormatError(
            label_path, f"'scores' has shape {scores_shape}, expected (Np, {', '.join(map(str, DENSE_SHAPE))})"
        )
    if coll_shape != scores_shape:
        raise GraspNetFormatError(
            collision_path,
            f"collision mask has shape {coll_shape} but {Path(str(label_path)).name} 'scores' has {scores_shape}",
        )
    return scores_shape[0]


def check_geometry_shapes(points: np.ndarray, offsets: np.ndarray, *, num_points: int, label_path) -> None:
    """points (Np,3) and offsets (Np,300,12,4,3) must agree with the scores' Np; GraspNetFormatError otherwise."""
    if tuple(np.shape(points)) != (num_points, 3):
        raise GraspNetFormatError(label_path, f"'points' has shape {np.shape(points)}, expected ({num_points}, 3)")
    want = (num_points, *DENSE_SHAPE, 3)
    if tuple(np.shape(offsets)) != want:
        raise GraspNetFormatError(label_path, f"'offsets' has shape {np.shape(offsets)}, expected {want}")


_VIEWS = fibonacci_views()


def expand_entries(
    points: np.ndarray,
    offsets: np.ndarray,
    scores: np.ndarray,
    *,
    object_id: int,
    entries: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
) -> GraspArray:
    """Selected (point, view, angle, depth) entries -> grasps in the OBJECT frame (pose = identity).

    Move them into a camera frame with GraspArray.transformed(T_cam<-obj); one expansion serves every
    frame of a scene because the objects do not move within a scene.
    """
    p, v, a, d = entries
    arr = dense_to_grasps(
        np.asarray(points, np.float32), offsets, scores, pose=np.eye(4), point_idx=p, view_idx=v, angle_idx=a, depth_idx=d, object_id=object_id, views=_VIEWS
    )
    return GraspArray(arr)
