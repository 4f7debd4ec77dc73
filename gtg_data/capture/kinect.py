"""Kinect v1 depth model (robot.md §1): intrinsics, 11-bit disparity <-> metres, noise and validity.

Inverse depth is linear in the raw disparity code kd: 1/Z = c - k kd (Khoshelham & Oude Elberink 2012),
so one code step is dZ ~ k Z^2 and a disparity noise sigma_d' gives sigma_Z = k sigma_d' Z^2
(= 1.43e-3 Z^2 m with k = 2.85e-3 1/m, sigma_d' = 0.5).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

RAW_INVALID = 2047  # robot.md §1: 11-bit code 2047 = no reading


@dataclass(frozen=True, kw_only=True)
class DisparityModel:
    """1/Z = c - k kd, Z in metres, kd the 11-bit raw code."""

    c: float = 3.145  # 1/m, robot.md §1 simulation recipe (Khoshelham constants)
    k: float = 2.85e-3  # 1/m per raw unit (robot.md §1)

    def to_raw(self, z_m: np.ndarray) -> np.ndarray:
        """Continuous (unrounded) code kd = (c - 1/Z) / k."""
        with np.errstate(divide="ignore"):
            return (self.c - 1.0 / np.asarray(z_m, np.float64)) / self.k

    def to_metres(self, kd: np.ndarray) -> np.ndarray:
        """Z = 1 / (c - k kd); codes that give no positive depth (or 2047) -> 0."""
        kd = np.asarray(kd, np.float64)
        inv = self.c - self.k * kd
        with np.errstate(divide="ignore"):
            z = np.where(inv > 0, 1.0 / np.where(inv > 0, inv, 1.0), 0.0)
        return np.where(kd >= RAW_INVALID, 0.0, z)


# Nicolas Burrus' fit of real Kinect v1 raw codes (robot.md §1): z = 1 / (3.3309495161 - 0.0030711016 kd)
BURRUS_DISPARITY = DisparityModel(c=3.3309495161, k=0.0030711016)


@dataclass(frozen=True, kw_only=True)
class KinectV1Config:
    """Simulated Kinect v1 depth camera (robot.md §1). Intrinsics: the TUM RGB-D / OpenNI default for
    depth registered to RGB (525, 525, 319.5, 239.5, no distortion) -- what the ROS/OpenNI driver
    publishes, and undistorted, so rendered rays and back-projection share one exact pinhole model."""

    width: int = 640  # robot.md §1: 640 x 480 depth stream
    height: int = 480
    fx: float = 525.0  # TUM / OpenNI default (robot.md §1 intrinsics table)
    fy: float = 525.0
    cx: float = 319.5
    cy: float = 239.5
    disparity_c: float = 3.145  # 1/m, inverse-depth offset of the noise recipe (robot.md §1)
    disparity_k: float = 2.85e-3  # 1/m per raw unit (robot.md §1)
    sigma_disparity: float = 0.5  # raw units; sigma_Z = k sigma Z^2 = 1.43e-3 Z^2 m (robot.md §1)
    noise_includes_quantisation: bool = True  # sigma_disparity is the total observed error: the Gaussian
    #   part is sqrt(sigma^2 - 1/12) so that after rounding the depth std is 1.43e-3 Z^2 [design choice]
    near_m: float = 0.5  # no reading closer than this (robot.md §1; a tabletop cell sees 0.7-1.0 m)
    far_m: float = 4.5  # no reading beyond this (robot.md §1)
    projector_baseline: float = 0.075  # IR projector offset along the camera +x axis, m (robot.md §1)
    shadow_tolerance: float = 2e-3  # m: a projector ray blocked more than this before the point -> shadow
    noise: bool = True  # False: exact depth (still quantised unless quantise=False)
    quantise: bool = True  # round to integer raw codes (1/8-px disparity step)

    def __post_init__(self):
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"KinectV1Config image size must be positive, got {self.width}x{self.height}")
        if not 0 < self.near_m < self.far_m:
            raise ValueError(f"KinectV1Config: need 0 < near_m < far_m, got near_m={self.near_m}, far_m={self.far_m}")
        if self.sigma_disparity < 0:
            raise ValueError("KinectV1Config.sigma_disparity must be >= 0")

    @property
    def intrinsics(self) -> np.ndarray:
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1.0]])

    @property
    def disparity(self) -> DisparityModel:
        return DisparityModel(c=self.disparity_c, k=self.disparity_k)

    def scaled(self, factor: float) -> KinectV1Config:
        """The same camera at a lower resolution (for fast tests): size and intrinsics scaled by factor."""
        from dataclasses import replace

        return replace(self, width=int(round(self.width * factor)), height=int(round(self.height * factor)),
                       fx=self.fx * factor, fy=self.fy * factor,
                       cx=(self.cx + 0.5) * factor - 0.5, cy=(self.cy + 0.5) * factor - 0.5)


def depth_sigma(z_m, *, config: KinectV1Config = KinectV1Config()) -> np.ndarray:
    """Model standard deviation sigma_Z = k sigma_d' Z^2 (m)."""
    return config.disparity_k * config.sigma_disparity * np.asarray(z_m, np.float64) ** 2


def apply_kinect_noise(z_m: np.ndarray, config: KinectV1Config, rng: np.random.Generator) -> np.ndarray:
    """Kinect-like measured depth from exact depth (robot.md §1 recipe): Z -> kd = (c - 1/Z)/k, add
    N(0, sigma^2), round to an integer code, back to metres; invalid (0) outside [near_m, far_m] and where
    the input is 0/non-finite. Returns float32 metres."""
    z = np.asarray(z_m, np.float64)
    valid = np.isfinite(z) & (z > 0)
    model = config.disparity
    kd = model.to_raw(np.where(valid, z, 1.0))
    if config.noise and config.sigma_disparity > 0:
        sigma = config.sigma_disparity
        if config.quantise and config.noise_includes_quantisation:
            sigma = float(np.sqrt(max(sigma**2 - 1.0 / 12.0, 0.0)))
        kd = kd + rng.normal(0.0, sigma, size=kd.shape)
    if config.quantise:
        kd = np.rint(kd)
    valid &= (kd >= 0) & (kd < RAW_INVALID)
    out = model.to_metres(np.where(valid, kd, RAW_INVALID))
    out = np.where(valid & (out >= config.near_m) & (out <= config.far_m), out, 0.0)
    return out.astype(np.float32)


def raw_to_metres(raw: np.ndarray, *, model: DisparityModel = BURRUS_DISPARITY, near_m: float = 0.5,
                  far_m: float = 4.5) -> np.ndarray:
    """Real Kinect 11-bit raw codes (uint16 0..2047) -> float32 metres, 0 where invalid or out of range."""
    z = model.to_metres(np.asarray(raw))
    return np.where((z >= near_m) & (z <= far_m), z, 0.0).astype(np.float32)
