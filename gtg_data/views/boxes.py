"""The gripper's own boxes (from its TOML: fingers, palm, full-body parts) posed at each grasp."""

from __future__ import annotations

import numpy as np

from gtg_data.grasp import GraspArray


def gripper_boxes(grasps: GraspArray, gripper, *, max_width: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(centres (N, B, 3) gripper frame, sizes (N, B, 3)) of the B collision boxes of every grasp.

    Widths are clipped to max_width first (None: LabelConfig's 0.1, as the relabeller tests them).
    """
    if max_width is None:
        from gtg_data.labels import LabelConfig

        max_width = LabelConfig().max_width
    w = np.minimum(grasps.widths.astype(np.float64), float(max_width))
    b = gripper.all_bounds(w, grasps.depths, grasps.heights)[:, : len(gripper.boxes)]  # (N, B, 6)
    lo, hi = b[..., 0::2], b[..., 1::2]
    return (lo + hi) / 2, np.clip(hi - lo, 0.0, None)


def inner_bounds(grasps: GraspArray, gripper, *, max_width: float | None = None) -> np.ndarray:
    """(N, 6) bounds of the gripper's inner (closing) region per grasp."""
    if max_width is None:
        from gtg_data.labels import LabelConfig

        max_width = LabelConfig().max_width
    w = np.minimum(grasps.widths.astype(np.float64), float(max_width))
    return gripper.all_bounds(w, grasps.depths, grasps.heights)[:, -1]


def to_camera(grasps: GraspArray, local: np.ndarray) -> np.ndarray:
    """Gripper-frame points (N, B, 3) of each grasp in the camera frame: p = R q + t."""
    R = grasps.rotations.astype(np.float64)
    t = grasps.translations.astype(np.float64)
    return np.einsum("nij,nbj->nbi", R, local) + t[:, None, :]
