"""Point-cloud preparation for GPG (gpg.md §2): back-projection, crop, voxel grid, normals, outliers.

Order as in GPG's `CandidatesGenerator::preprocessPointCloud` for an unorganised cloud (the pygpg
case): [outlier removal] -> workspace crop -> voxel grid -> normals (radius 3 cm) oriented towards the
camera. The paper disables the outlier removal, so it is off by default.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from gtg_data.candidates.normals import RadiusNormals, radius_normals_of
from gtg_data.geometry import backproject, voxel_bounds, voxel_sums

log = logging.getLogger(__name__)

VOXEL_OUTPUTS = ("corner", "centroid")


def validate_box(owner: str, lo, hi) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """A workspace box (workspace_min, workspace_max) as float 3-tuples; ValueError naming `owner` otherwise."""
    lo = tuple(float(v) for v in lo)
    hi = tuple(float(v) for v in hi)
    if len(lo) != 3 or len(hi) != 3:
        raise ValueError(f"{owner}.workspace_min/workspace_max must have 3 values each")
    if any(a >= b for a, b in zip(lo, hi)):
        raise ValueError(f"{owner}.workspace_min {lo} must be < workspace_max {hi}")
    return lo, hi


@dataclass(frozen=True, kw_only=True)
class CloudConfig:
    """Parameters of the cloud preparation; defaults are GPG's (gpg.md §2) unless noted."""

    workspace_min: tuple[float, float, float] = (-1.0, -1.0, -1.0)  # GPG cfg: +-1 m cube, strict crop
    workspace_max: tuple[float, float, float] = (1.0, 1.0, 1.0)
    voxelize: bool = True  # GPG default on
    voxel_size: float = 0.003  # GPG hard-codes 3 mm
    # "corner" = GPG's lower voxel corner (quirk 5, biases points by -cell/2 per axis);
    # "centroid" = mean of the points in the voxel (the fix, our default).
    voxel_output: str = "centroid"
    normal_radius: float = 0.03  # PCL NormalEstimationOMP radius in GPG/pygpg
    normal_min_neighbors: int = 3  # points with fewer radius neighbours get no reliable normal -> dropped
    # Viewpoint as a row-major 4x4 camera pose in the cloud frame (identity: cloud in the camera frame).
    viewpoint_pose: tuple[float, ...] = tuple(np.eye(4).ravel().tolist())
    # GPG quirk 4: the CLI reads the camera position from elements 3, 6, 9 of the row-major pose
    # (correct only for identity). False = use the translation column (fixed).
    quirk_viewpoint_elements: bool = False
    remove_outliers: bool = False  # GtG 2.0 disables GPG's statistical outlier removal
    outlier_k: int = 50  # PCL MeanK
    outlier_std: float = 1.0  # PCL StddevMulThresh

    def __post_init__(self):
        lo, hi = validate_box("CloudConfig", self.workspace_min, self.workspace_max)
        object.__setattr__(self, "workspace_min", lo)  # normalised in place: the config is frozen
        object.__setattr__(self, "workspace_max", hi)
        if not (np.isfinite(self.voxel_size) and self.voxel_size > 0):
            raise ValueError(f"CloudConfig.voxel_size must be > 0, got {self.voxel_size}")
        if self.voxel_output not in VOXEL_OUTPUTS:
            raise ValueError(f"CloudConfig.voxel_output must be one of {VOXEL_OUTPUTS}, got {self.voxel_output!r}")
        if not (np.isfinite(self.normal_radius) and self.normal_radius > 0):
            raise ValueError(f"CloudConfig.normal_radius must be > 0, got {self.normal_radius}")
        if self.normal_min_neighbors < 3:
            raise ValueError(f"CloudConfig.normal_min_neighbors must be >= 3, got {self.normal_min_neighbors}")
        object.__setattr__(self, "viewpoint_pose",
                           tuple(float(v) for v in np.asarray(self.viewpoint_pose, np.float64).ravel()))
        if len(self.viewpoint_pose) != 16 or not np.all(np.isfinite(self.viewpoint_pose)):
            raise ValueError("CloudConfig.viewpoint_pose must be 16 finite numbers (row-major 4x4)")
        if self.outlier_k < 1:
            raise ValueError(f"CloudConfig.outlier_k must be >= 1, got {self.outlier_k}")
        if not self.outlier_std > 0:
            raise ValueError(f"CloudConfig.outlier_std must be > 0, got {self.outlier_std}")

    @property
    def camera_position(self) -> np.ndarray:
        """Viewpoint the normals are oriented towards (gpg.md §8 quirk 4 as an option)."""
        pose = np.asarray(self.viewpoint_pose, np.float64)
        if self.quirk_viewpoint_elements:
            return pose[[3, 6, 9]].copy()
        return pose.reshape(4, 4)[:3, 3].copy()


@dataclass
class PreparedCloud:
    """A processed cloud: points (N,3) float64 and unit normals (N,3) pointing towards the camera.

    `estimate` keeps the radius estimate of the voxel cloud before the drop of isolated points, so that the
    preparation of a similar cloud (prepare_cloud's `like`) can reuse it.
    """

    points: np.ndarray
    normals: np.ndarray
    estimate: RadiusNormals | None = field(default=None, repr=False, compare=False)

    def __len__(self) -> int:
        return len(self.points)

    @classmethod
    def empty(cls) -> PreparedCloud:
        return cls(np.zeros((0, 3)), np.zeros((0, 3)))


def check_points(points, name: str = "points") -> np.ndarray:
    """(N,3) float64 array of the finite rows; ValueError on a wrong shape, warning on dropped rows."""
    arr = np.asarray(points, dtype=np.float64)
    if arr.size == 0:
        return arr.reshape(0, 3)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name} must have shape (N, 3), got {arr.shape}")
    finite = np.isfinite(arr).all(axis=1)
    if not finite.all():
        log.warning("%s: dropping %d of %d points with NaN/inf coordinates", name, int((~finite).sum()), len(arr))
        arr = arr[finite]
    return arr


def cloud_from_depth(depth_m: np.ndarray, K: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """Camera-frame points of the valid pixels of a metric depth image inside `mask` (workspace or objects)."""
    depth_m = np.asarray(depth_m)
    if depth_m.ndim != 2:
        raise ValueError(f"depth must be a 2-D image, got shape {depth_m.shape}")
    K = np.asarray(K, np.float64)
    if K.shape != (3, 3) or not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise ValueError(f"intrinsics K must be a finite (3,3) matrix with fx, fy > 0, got {K.tolist()}")
    if mask is not None:
        mask = np.asarray(mask)
        if mask.shape != depth_m.shape:
            raise ValueError(f"mask shape {mask.shape} does not match depth shape {depth_m.shape}")
    points, _ = backproject(depth_m, K, mask)
    return points.astype(np.float64)


def crop_box(points: np.ndarray, lo, hi) -> np.ndarray:
    """Boolean mask of points strictly inside the axis-aligned box (lo, hi) (GPG's strict crop)."""
    lo = np.asarray(lo, np.float64)
    hi = np.asarray(hi, np.float64)
    return np.all((points > lo) & (points < hi), axis=1)


def voxel_grid(points: np.ndarray, cell: float, output: str = "centroid") -> np.ndarray:
    """GPG voxel grid: index = floor((p - min)/cell); one point per voxel at its lower corner or centroid.

    Output order: voxels sorted by (ix, iy, iz). Each centroid is its points' sum in input order divided by
    their count: a compiled hash-grid pass (:func:`gtg_data.geometry.voxel_sums`), bit for bit
    :func:`voxel_grid_reference`.
    """
    pts = np.ascontiguousarray(points, np.float64)
    if len(pts) == 0:
        return pts.reshape(0, 3)
    lo, hi = voxel_bounds(pts)
    if not (np.isfinite(lo).all() and np.isfinite(hi).all()):
        return voxel_grid_reference(pts, cell, output)  # NaN/inf rows: numpy's own semantics
    dims = np.floor((hi - lo) / cell) + 1  # = max(floor((p - lo) / cell)) + 1: both steps are monotone in p
    if float(dims[0]) * float(dims[1]) * float(dims[2]) >= 2.0**62:
        return voxel_grid_reference(pts, cell, output)
    dims = dims.astype(np.int64)
    keys, sums, counts = voxel_sums(pts, lo, float(cell), dims)
    order = np.argsort(keys)  # unique keys; the linear key sorts as (ix, iy, iz)
    if output == "corner":
        k = keys[order]
        uniq = np.stack([k // (dims[1] * dims[2]), (k // dims[2]) % dims[1], k % dims[2]], axis=1)
        return lo + uniq * cell
    return sums[order] / counts[order, None]


def voxel_grid_reference(points: np.ndarray, cell: float, output: str = "centroid") -> np.ndarray:
    """NumPy reference of :func:`voxel_grid` (``np.unique`` of the linear key and ``np.bincount`` sums)."""
    if len(points) == 0:
        return points.reshape(0, 3)
    origin = points.min(axis=0)
    idx = np.floor((points - origin) / cell).astype(np.int64)
    dims = idx.max(axis=0) + 1
    if float(dims[0]) * dims[1] * dims[2] < 2**62:
        key = (idx[:, 0] * dims[1] + idx[:, 1]) * dims[2] + idx[:, 2]
        ukey, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)
        uniq = np.stack([ukey // (dims[1] * dims[2]), (ukey // dims[2]) % dims[1], ukey % dims[2]], axis=1)
    else:  # astronomically large extent: fall back to row-wise unique
        uniq, inverse, counts = np.unique(idx, axis=0, return_inverse=True, return_counts=True)
    if output == "corner":
        return origin + uniq * cell
    inverse = inverse.reshape(-1)
    sums = np.stack([np.bincount(inverse, weights=points[:, a], minlength=len(uniq)) for a in range(3)], axis=1)
    return sums / counts[:, None]


def remove_statistical_outliers(points: np.ndarray, k: int = 50, std_ratio: float = 1.0) -> np.ndarray:
    """PCL StatisticalOutlierRemoval: keep p iff mean distance to its k NN <= mu + std_ratio * sigma."""
    from scipy.spatial import cKDTree

    if len(points) <= 1:
        return np.ones(len(points), bool)
    kk = min(k, len(points) - 1)
    dist, _ = cKDTree(points).query(points, k=kk + 1)
    mean_d = dist[:, 1:].mean(axis=1)
    return mean_d <= mean_d.mean() + std_ratio * mean_d.std()


def estimate_normals(points: np.ndarray, radius: float, camera: np.ndarray, *, min_neighbors: int = 3,
                     previous: RadiusNormals | None = None):
    """Unit normals from the covariance of all points within `radius` (PCL NormalEstimation), n.(p-cam) < 0.

    Returns (normals (N,3), ok (N,) bool); ok is False where fewer than `min_neighbors` points lie within
    the radius (the plane fit is undefined there). The unoriented normals are Open3D's radius estimate,
    computed by the compiled grid pass of :mod:`gtg_data.candidates.normals` (reusing `previous`, the
    estimate of a similar cloud, where that is exact).
    """
    est = radius_normals_of(points, radius, previous=previous)
    return orient_normals(est.normals, est.counts >= min_neighbors, points, camera)


def _estimate(points, config: CloudConfig, previous: RadiusNormals | None):
    est = radius_normals_of(points, config.normal_radius, previous=previous)
    normals, ok = orient_normals(est.normals, est.counts >= config.normal_min_neighbors, points,
                                 config.camera_position)
    return normals, ok, est


def estimate_normals_open3d(points: np.ndarray, radius: float, camera: np.ndarray, *, min_neighbors: int = 3):
    """Reference of :func:`estimate_normals`: Open3D's estimate and a cKDTree k-th neighbour test."""
    from scipy.spatial import cKDTree

    from gtg_data.candidates.normals import open3d_normals

    # >= min_neighbors points (itself included) within the radius <=> the min_neighbors-th NN is inside it
    kth, _ = cKDTree(points).query(points, k=[min_neighbors])
    return orient_normals(open3d_normals(points, radius), kth[:, 0] <= radius, points, camera)


def orient_normals(normals: np.ndarray, ok: np.ndarray, points: np.ndarray, camera: np.ndarray):
    """Normalise the rows flagged `ok` (clearing it where a normal is degenerate) and turn every normal
    towards the camera; returns (normals, ok)."""
    normals = np.array(normals, np.float64)
    ok = ok & np.isfinite(normals).all(axis=1)
    norm = np.linalg.norm(normals, axis=1)
    ok &= norm > 0.5
    normals[ok] /= norm[ok, None]
    flip = np.einsum("ij,ij->i", normals, points - camera) > 0
    normals[flip] *= -1.0
    return normals, ok


def prepare_cloud(points: np.ndarray, config: CloudConfig = CloudConfig(), *,
                  like: PreparedCloud | None = None) -> PreparedCloud:
    """GPG preprocessing of a cloud given in the camera frame (or the frame of `config.viewpoint_pose`).

    `like`: a prepared cloud of the same view (the raw cloud, when this is its inpainted copy); the normals
    of the voxels the two share are taken from it wherever that gives the same result bit for bit.
    """
    pts = check_points(points)
    if len(pts) == 0:
        log.warning("prepare_cloud: empty cloud")
        return PreparedCloud.empty()
    if config.remove_outliers:
        pts = pts[remove_statistical_outliers(pts, config.outlier_k, config.outlier_std)]
    pts = pts[crop_box(pts, config.workspace_min, config.workspace_max)]
    if config.voxelize:
        pts = voxel_grid(pts, config.voxel_size, config.voxel_output)
    if len(pts) < config.normal_min_neighbors:
        log.warning("prepare_cloud: only %d points left after crop/voxel grid; need >= %d for normals",
                    len(pts), config.normal_min_neighbors)
        return PreparedCloud.empty()
    normals, ok, est = _estimate(pts, config, like.estimate if like is not None else None)
    if not ok.all():
        log.debug("prepare_cloud: dropping %d isolated points without a normal", int((~ok).sum()))
    return PreparedCloud(pts[ok], normals[ok], est)
