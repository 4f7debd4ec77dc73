"""GraspNet's approach views and dense-label decoding maths (graspnet.md §b.3, §b.4).

Shared by the dense-label writer (synth), the mismatch analysis (expanding labels into grasps) and the
evaluator, so the convention lives in exactly one place.
"""

from __future__ import annotations

import numpy as np

NUM_VIEWS = 300
NUM_ANGLES = 12
NUM_DEPTHS = 4
GOLDEN_PHI = (np.sqrt(5.0) - 1.0) / 2.0


def fibonacci_views(n: int = NUM_VIEWS, *, dtype=np.float32) -> np.ndarray:
    """(n, 3) unit view vectors on the Fibonacci lattice; a view points from the grasp point outwards.

    graspnetAPI computes this in float32 (view_0 = (0.0815817, 0, -0.9966667)); pass dtype=np.float64
    for the baseline's float64 variant.
    """
    i = np.arange(n, dtype=dtype)
    phi = dtype(GOLDEN_PHI) if dtype is np.float32 else GOLDEN_PHI
    z = (2 * i + 1) / dtype(n) - 1
    r = np.sqrt(1 - z * z)
    x = r * np.cos(2 * dtype(np.pi) * i * phi)
    y = r * np.sin(2 * dtype(np.pi) * i * phi)
    return np.stack([x, y, z], axis=1).astype(dtype)


def label_angles() -> np.ndarray:
    """In-plane angles of the 12 angle bins: a * pi / 12 (0 .. 165 deg)."""
    return np.arange(NUM_ANGLES) * np.pi / NUM_ANGLES


def label_depths() -> np.ndarray:
    """Depths of the 4 depth bins: (d + 1) * 0.01 m."""
    return (np.arange(NUM_DEPTHS) + 1) * 0.01


def viewpoint_to_matrix(approach: np.ndarray, angle: np.ndarray | float = 0.0) -> np.ndarray:
    """Batched "viewpoint to matrix": approach (N, 3) (any nonzero length), in-plane angle (N,) -> (N, 3, 3).

    y0 = (-a_y, a_x, 0) (or (0, 1, 0) when exactly zero), x = a/|a|, y = y0/|y0|, z = x cross y,
    R = [x y z] @ Rx(angle). Column 0 is the approach. Result float32, as graspnetAPI.
    """
    a = np.asarray(approach, np.float64).reshape(-1, 3)
    n = len(a)
    angle = np.broadcast_to(np.asarray(angle, np.float64), (n,))
    y0 = np.stack([-a[:, 1], a[:, 0], np.zeros(n)], axis=1)
    zero = np.all(y0 == 0, axis=1)
    y0[zero] = (0.0, 1.0, 0.0)
    x = a / np.linalg.norm(a, axis=1, keepdims=True)
    y = y0 / np.linalg.norm(y0, axis=1, keepdims=True)
    z = np.cross(x, y)
    B = np.stack([x, y, z], axis=2)
    c, s = np.cos(angle), np.sin(angle)
    Rx = np.zeros((n, 3, 3))
    Rx[:, 0, 0] = 1
    Rx[:, 1, 1] = c
    Rx[:, 1, 2] = -s
    Rx[:, 2, 1] = s
    Rx[:, 2, 2] = c
    return (B @ Rx).astype(np.float32)


def dense_to_grasps(
    points: np.ndarray,
    offsets: np.ndarray,
    scores: np.ndarray,
    *,
    pose: np.ndarray,
    point_idx: np.ndarray,
    view_idx: np.ndarray,
    angle_idx: np.ndarray,
    depth_idx: np.ndarray,
    object_id: int,
    views: np.ndarray | None = None,
) -> np.ndarray:
    """Selected dense labels of one object -> (N, 17) grasps in the frame of `pose` (T_cam<-obj).

    rotation = R_T @ viewpoint_to_matrix(-view_v, theta), translation = R_T @ points[p] + t_T,
    width from offsets, height 0.02, depth from offsets, score = 1.1 - mu (graspnet.md §b.4).
    """
    views = fibonacci_views() if views is None else views
    pose = np.asarray(pose, np.float64)
    off = offsets[point_idx, view_idx, angle_idx, depth_idx]
    theta, depth, width = off[:, 0], off[:, 1], off[:, 2]
    R = viewpoint_to_matrix(-views[view_idx], theta).astype(np.float64)
    R = pose[:3, :3] @ R
    t = points[point_idx].astype(np.float64) @ pose[:3, :3].T + pose[:3, 3]
    mu = scores[point_idx, view_idx, angle_idx, depth_idx]
    n = len(point_idx)
    out = np.zeros((n, 17), np.float32)
    out[:, 0] = 1.1 - mu
    out[:, 1] = width
    out[:, 2] = 0.02
    out[:, 3] = depth
    out[:, 4:13] = R.reshape(n, 9)
    out[:, 13:16] = t
    out[:, 16] = object_id
    return out
