"""Fixed facts of the GraspNet-1Billion layout (graspnet.md §a, §e)."""

from __future__ import annotations

import numpy as np

from gtg_data.cameras import CAMERAS  # the two cameras, one folder each (§a.1)

NUM_SCENES = 190  # scene ids 0..189 (§a.1)
NUM_FRAMES = 256  # annotation ids 0..255 per camera per scene (§a.1)
IMAGE_SIZE = (1280, 720)  # (width, height) of every rgb/depth/label PNG, both cameras (§a.2)
FACTOR_DEPTH = 1000.0  # depth PNG value per metre (§a.2)

SPLITS: dict[str, range] = {
    "train": range(0, 100),
    "test": range(100, 190),
    "test_seen": range(100, 130),
    "test_similar": range(130, 160),
    "test_novel": range(160, 190),
}

# GraspNet's per-camera intrinsics (fx, fy, cx, cy), graspnetAPI utils.get_camera_intrinsic (§e).
CAMERA_INTRINSICS: dict[str, tuple[float, float, float, float]] = {
    "kinect": (631.55, 631.21, 638.43, 366.50),
    "realsense": (927.17, 927.37, 651.32, 349.62),
}


def intrinsic_matrix(camera: str) -> np.ndarray:
    """3x3 K of a GraspNet camera from §e; ValueError for an unknown camera name."""
    check_camera(camera)
    fx, fy, cx, cy = CAMERA_INTRINSICS[camera]
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def camera_from_intrinsics(K, *, rtol: float = 0.01) -> str | None:
    """The GraspNet camera whose (fx, fy, cx, cy) match K within rtol, else None (another camera)."""
    K = np.asarray(K, np.float64)
    if K.shape != (3, 3):
        return None
    got = np.array([K[0, 0], K[1, 1], K[0, 2], K[1, 2]])
    for name, ref in CAMERA_INTRINSICS.items():
        if np.allclose(got, ref, rtol=rtol):
            return name
    return None


def check_camera(camera: str) -> str:
    """Return `camera` if it is "kinect" or "realsense", else raise ValueError."""
    if camera not in CAMERAS:
        raise ValueError(f"unknown camera {camera!r}; expected one of {CAMERAS}")
    return camera


def check_scene_id(scene_id) -> int:
    """Return the scene id as int if it is in 0..189, else raise ValueError."""
    try:
        sid = int(scene_id)
    except (TypeError, ValueError):
        raise ValueError(f"scene id {scene_id!r} is not an integer") from None
    if sid != scene_id or not 0 <= sid < NUM_SCENES:
        raise ValueError(f"scene id {scene_id!r} outside 0..{NUM_SCENES - 1}")
    return sid


def split_scene_ids(split: str) -> list[int]:
    """Scene ids of a named split (train, test, test_seen, test_similar, test_novel)."""
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r}; expected one of {sorted(SPLITS)}")
    return list(SPLITS[split])
