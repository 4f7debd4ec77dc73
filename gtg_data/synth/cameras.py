"""Camera path on a spherical cap above the table, looking at its centre (GraspNet-style 256 views)."""

from __future__ import annotations

import numpy as np

from gtg_data.geometry import make_transform
from gtg_data.synth.config import SynthConfig


def look_at(eye, target) -> np.ndarray:
    """T_table<-cam for a camera at `eye` whose +z looks at `target`, +y pointing down (image upright)."""
    eye, target = np.asarray(eye, np.float64), np.asarray(target, np.float64)
    z = target - eye
    z /= np.linalg.norm(z)
    up = np.array([0.0, 0.0, 1.0])
    y = -(up - up.dot(z) * z)
    n = np.linalg.norm(y)
    y = np.array([0.0, 1.0, 0.0]) if n < 1e-9 else y / n
    x = np.cross(y, z)
    return make_transform(np.stack([x, y, z], axis=1), eye)


def trajectory(config: SynthConfig, rng: np.random.Generator) -> np.ndarray:
    """(trajectory_length, 4, 4) T_table<-cam: one azimuth turn starting at a random angle, with elevation and
    distance oscillating over their ranges, all looking at (0, 0, look_at_height)."""
    n = config.trajectory_length
    s = np.arange(n) / n
    az = rng.uniform(0, 2 * np.pi) + 2 * np.pi * s
    e0, e1 = np.deg2rad(config.elevation_deg_range)
    el = e0 + (e1 - e0) * 0.5 * (1 - np.cos(2 * np.pi * config.elevation_cycles * s))
    d0, d1 = config.distance_range
    dist = d0 + (d1 - d0) * 0.5 * (1 - np.cos(2 * np.pi * config.distance_cycles * s + np.pi / 3))
    target = np.array([0.0, 0.0, config.look_at_height])
    eyes = target + np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], axis=1) * dist[:, None]
    return np.stack([look_at(e, target) for e in eyes])


def frame_indices(frames: int, config: SynthConfig) -> np.ndarray:
    """Trajectory positions of the F written frames: spread evenly (frame i <- round(i * L / F))."""
    if not 1 <= frames <= config.trajectory_length:
        raise ValueError(f"frames must be in 1..{config.trajectory_length}, got {frames}")
    return np.floor(np.arange(frames) * config.trajectory_length / frames).astype(int)


def rs_wrt_kn(config: SynthConfig) -> np.ndarray:
    """T_kinect<-realsense of the two-camera rig (fixed offset, no rotation)."""
    return make_transform(np.eye(3), config.rs_wrt_kn_offset)
