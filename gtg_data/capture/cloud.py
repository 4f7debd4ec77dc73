"""Cloud processing of the real-world pipeline (paper, sec:realworld_pipeline): depth -> points in the
robot base frame -> weighted kNN denoising (k = 10) -> 2 mm voxel downsampling."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from gtg_data.capture.base import Capture
from gtg_data.config import load_toml
from gtg_data.errors import SchemaError
from gtg_data.geometry import backproject, transform_points, voxel_downsample_mean


@dataclass(frozen=True, kw_only=True)
class CloudProcessConfig:
    """Parameters of the cell's cloud processing (paper values where given)."""

    knn_k: int = 10  # paper: weighted k-nearest-neighbours filter, k = 10
    knn_bandwidth_scale: float = 1.0  # Gaussian bandwidth = scale x the point's median neighbour distance [design choice]
    outlier_std_ratio: float = 2.0  # drop points whose mean kNN distance > mean + ratio * std [design choice]
    voxel_size: float = 0.002  # paper: 2 mm voxel downsampling
    crop_min: tuple[float, float, float] = (-0.25, -0.25, -0.62)  # base-frame workspace box, m [cell layout]
    crop_max: tuple[float, float, float] = (0.25, 0.25, -0.30)
    crop: bool = True  # crop to [crop_min, crop_max] before denoising

    def __post_init__(self):
        if self.knn_k < 2:
            raise ValueError(f"CloudProcessConfig.knn_k must be >= 2, got {self.knn_k}")
        if self.voxel_size < 0:
            raise ValueError(f"CloudProcessConfig.voxel_size must be >= 0, got {self.voxel_size}")


@dataclass(frozen=True, kw_only=True)
class Calibration:
    """Extrinsic (and optionally intrinsic) calibration of the cell camera."""

    camera_to_base: np.ndarray  # (4,4) T_base<-camera optical frame
    intrinsics: np.ndarray | None = None  # (3,3) K, when the file has one
    source: str = ""

    def to_dict(self) -> dict:
        d = {"camera_to_base": self.camera_to_base.tolist()}
        if self.intrinsics is not None:
            d["intrinsics"] = self.intrinsics.tolist()
        return d


def load_calibration(path: str | Path) -> Calibration:
    """Read a calibration file: TOML or JSON with `camera_to_base` (4x4 rows) and optional `intrinsics` (3x3)."""
    path = Path(path)
    if not path.is_file():
        raise SchemaError(path, "calibration file not found (expected TOML or JSON with a 4x4 'camera_to_base')")
    if path.suffix.lower() == ".json":
        try:
            data = json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise SchemaError(path, f"not valid JSON: {exc}") from exc
    else:
        data = load_toml(path)
    if "camera_to_base" not in data:
        raise SchemaError(path, f"missing key 'camera_to_base'; found {sorted(data)}")
    T = np.asarray(data["camera_to_base"], np.float64)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise SchemaError(path, f"'camera_to_base' must be a finite 4x4 matrix, got shape {T.shape}")
    R = T[:3, :3]
    if np.abs(R @ R.T - np.eye(3)).max() > 1e-4 or abs(np.linalg.det(R) - 1) > 1e-4 or np.abs(T[3] - [0, 0, 0, 1]).max() > 1e-9:
        raise SchemaError(path, "'camera_to_base' is not a rigid transform (rotation not orthonormal or last row != 0 0 0 1)")
    K = None
    if "intrinsics" in data:
        K = np.asarray(data["intrinsics"], np.float64)
        if K.shape != (3, 3):
            raise SchemaError(path, f"'intrinsics' must be 3x3, got shape {K.shape}")
    return Calibration(camera_to_base=T, intrinsics=K, source=str(path))


def save_calibration(path: str | Path, calib: Calibration) -> None:
    """Write a calibration as JSON (the format load_calibration reads)."""
    Path(path).write_text(json.dumps(calib.to_dict(), indent=2))


def weighted_knn_denoise(points: np.ndarray, *, k: int = 10, bandwidth_scale: float = 1.0,
                         outlier_std_ratio: float = 2.0) -> np.ndarray:
    """Replace each point by the Gaussian-weighted mean of its k nearest neighbours (itself included).

    Weights w_j = exp(-d_j^2 / (2 s^2)), s = bandwidth_scale x the point's median neighbour distance, so
    the filter adapts to the local sampling density. Statistical outliers (mean neighbour distance beyond
    mean + outlier_std_ratio x std over the cloud) are removed first. Vectorised with one cKDTree query.
    """
    pts = np.asarray(points, np.float64)
    if len(pts) <= k:
        return pts.astype(np.float32)
    tree = cKDTree(pts)
    dist, idx = tree.query(pts, k=k + 1)  # column 0 is the point itself
    mean_d = dist[:, 1:].mean(axis=1)
    keep = np.ones(len(pts), bool)
    if outlier_std_ratio > 0:
        keep = mean_d <= mean_d.mean() + outlier_std_ratio * mean_d.std()
    s = bandwidth_scale * np.median(dist[:, 1:], axis=1)
    s = np.maximum(s, 1e-9)[:, None]
    w = np.exp(-(dist**2) / (2 * s * s))
    out = np.einsum("nk,nkd->nd", w, pts[idx]) / w.sum(axis=1, keepdims=True)
    return out[keep].astype(np.float32)


def process_capture(capture: Capture, *, config: CloudProcessConfig = CloudProcessConfig(),
                    camera_to_base: np.ndarray | None = None) -> np.ndarray:
    """Capture -> (N,3) float32 base-frame cloud: back-project, transform, crop, denoise, voxel-downsample."""
    T = capture.camera_to_base if camera_to_base is None else np.asarray(camera_to_base, np.float64)
    if T is None:
        raise ValueError(f"capture {capture.index} ({capture.frame_id}) has no camera_to_base; pass a calibration file")
    pts_cam, _ = backproject(capture.depth, capture.intrinsics)
    pts = transform_points(T, pts_cam.astype(np.float64))
    if config.crop:
        lo, hi = np.asarray(config.crop_min), np.asarray(config.crop_max)
        pts = pts[np.all((pts >= lo) & (pts <= hi), axis=1)]
    pts = weighted_knn_denoise(pts, k=config.knn_k, bandwidth_scale=config.knn_bandwidth_scale, outlier_std_ratio=config.outlier_std_ratio)
    if config.voxel_size > 0 and len(pts):
        pts = voxel_downsample_mean(pts, config.voxel_size)
    return np.asarray(pts, np.float32)
