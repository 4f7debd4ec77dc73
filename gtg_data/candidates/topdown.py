"""Heuristic 4-DoF top-down candidate generator (paper sec:realworld_pipeline, robot.md §5).

In a table frame (z up, table plane z = z_table): crop to the workspace box, drop points below
z_table + table_margin, quantise the rest to a 1 cm grid in x, y, z (nearest grid node), replicate each
occupied node at z - k * level_step down to z_table + z_min, and combine every position with the yaw
set (30 deg steps over 180 deg, or over 360 deg). Each candidate approaches straight down:
R = [x | y | z] with x = (0,0,-1), y = (cos psi, sin psi, 0), z = x cross y. Output is expressed in the
input cloud's frame.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from gtg_data.candidates.candidate_set import SOURCE_RAW, CandidateSet, empty_provenance
from gtg_data.candidates.cloud import check_points, validate_box
from gtg_data.grasp import GraspArray
from gtg_data.open3d_import import load_open3d

log = logging.getLogger(__name__)

TOPDOWN_EXTRA = {"cell_ix": np.int32, "cell_iy": np.int32, "cell_iz": np.int32, "level": np.int16}


@dataclass(frozen=True, kw_only=True)
class TopDownConfig:
    """Parameters of the 4-DoF generator; grid, yaw step and width from the paper."""

    workspace_min: tuple[float, float, float] = (-10.0, -10.0, -10.0)  # table-frame crop box (strict); default: no crop
    workspace_max: tuple[float, float, float] = (10.0, 10.0, 10.0)
    z_table: float = 0.0  # table plane height in the table frame
    table_margin: float = 0.01  # [design choice] points below z_table + margin count as table
    grid: float = 0.01  # paper: 1 cm intervals in x, y, z
    level_step: float = 0.01  # [design choice] replicas every grid step downwards
    z_min: float = 0.01  # [design choice] lowest replica height above the table (GtG 1.0: 0.01)
    max_levels: int = 0  # cap on replicas per seed below it (0 = down to z_min)
    yaw_step_deg: float = 30.0  # paper: 30 deg increments
    yaw_range_deg: float = 180.0  # 180: 6 yaws (parallel gripper symmetric); 360: 12 yaws
    width: float = 0.10  # paper: fixed 10 cm width
    height: float = 0.02  # GraspNet convention
    depth: float = 0.02  # [design choice] robot.md §5

    def __post_init__(self):
        lo, hi = validate_box("TopDownConfig", self.workspace_min, self.workspace_max)
        object.__setattr__(self, "workspace_min", lo)  # normalised in place: the config is frozen
        object.__setattr__(self, "workspace_max", hi)
        for name in ("grid", "level_step", "yaw_step_deg", "width", "height"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"TopDownConfig.{name} must be > 0, got {v}")
        for name in ("table_margin", "z_min", "depth"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"TopDownConfig.{name} must be >= 0, got {v}")
        if self.yaw_range_deg not in (180.0, 360.0):
            raise ValueError(f"TopDownConfig.yaw_range_deg must be 180 or 360, got {self.yaw_range_deg}")
        if self.yaw_step_deg > self.yaw_range_deg:
            raise ValueError(f"TopDownConfig.yaw_step_deg {self.yaw_step_deg} exceeds yaw_range_deg")
        if self.max_levels < 0:
            raise ValueError(f"TopDownConfig.max_levels must be >= 0, got {self.max_levels}")

    @property
    def yaws(self) -> np.ndarray:
        """Yaw angles (rad): 0, step, ... < range."""
        deg = np.arange(0.0, self.yaw_range_deg - 1e-9, self.yaw_step_deg)
        return np.deg2rad(deg)


def topdown_rotations(yaws: np.ndarray) -> np.ndarray:
    """(Y,3,3) top-down rotations in the table frame: x = (0,0,-1), y = (cos, sin, 0), z = x cross y."""
    c, s = np.cos(yaws), np.sin(yaws)
    x = np.broadcast_to([0.0, 0.0, -1.0], (len(yaws), 3))
    y = np.stack([c, s, np.zeros_like(c)], axis=1)
    z = np.cross(x, y)
    return np.stack([x, y, z], axis=-1)


def generate_topdown(points: np.ndarray, T_table_from_cloud: np.ndarray,
                     config: TopDownConfig = TopDownConfig()) -> CandidateSet:
    """4-DoF candidates for a cloud; `T_table_from_cloud` (4,4) maps cloud points to the table frame (z up)."""
    T = np.asarray(T_table_from_cloud, np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ValueError(f"T_table_from_cloud must be a finite (4,4) matrix, got shape {T.shape}")
    Rt = T[:3, :3]
    if np.abs(Rt @ Rt.T - np.eye(3)).max() > 1e-4 or np.linalg.det(Rt) < 0:
        raise ValueError("T_table_from_cloud must be a rigid transform (orthonormal rotation, det +1)")
    pts = check_points(points)
    if len(pts) == 0:
        log.warning("generate_topdown: empty cloud; no candidates")
        return CandidateSet.empty(TOPDOWN_EXTRA)
    p = pts @ Rt.T + T[:3, 3]
    lo, hi = np.asarray(config.workspace_min), np.asarray(config.workspace_max)
    p = p[np.all((p > lo) & (p < hi), axis=1)]
    p = p[p[:, 2] >= config.z_table + config.table_margin]
    if len(p) == 0:
        log.warning("generate_topdown: no point above the table inside the workspace; no candidates")
        return CandidateSet.empty(TOPDOWN_EXTRA)
    g = config.grid
    seeds = np.unique(np.round(p / g).astype(np.int64), axis=0)  # (S,3) grid nodes
    floor_z = config.z_table + config.z_min
    # number of replicas per seed: levels k = 0..L with z - k*step >= floor_z
    z_seed = seeds[:, 2] * g
    n_lv = np.floor((z_seed - floor_z) / config.level_step + 1e-9).astype(np.int64) + 1
    n_lv = np.maximum(n_lv, 1)  # the seed itself is always kept
    if config.max_levels:
        n_lv = np.minimum(n_lv, config.max_levels + 1)
    seed_of = np.repeat(np.arange(len(seeds)), n_lv)
    level = np.arange(int(n_lv.sum())) - np.repeat(np.cumsum(n_lv) - n_lv, n_lv)
    xyz = seeds[seed_of] * g
    xyz = xyz.astype(np.float64)
    xyz[:, 2] = z_seed[seed_of] - level * config.level_step
    # deduplicate positions (a replica may coincide with another seed or replica): keep the copy with the
    # lowest level (closest to an observed point), then restore the seed-major order
    qkey = np.round(xyz / 1e-6).astype(np.int64)  # micrometre key: replicas of equal height coincide
    by_level = np.argsort(level, kind="stable")
    _, first = np.unique(qkey[by_level], axis=0, return_index=True)
    first = np.sort(by_level[first])
    xyz, seed_of, level = xyz[first], seed_of[first], level[first]

    yaws = config.yaws
    Ry = topdown_rotations(yaws)
    n_pos, n_yaw = len(xyz), len(yaws)
    pos_i = np.repeat(np.arange(n_pos), n_yaw)
    yaw_i = np.tile(np.arange(n_yaw), n_pos)
    grasps = GraspArray.from_components(Ry[yaw_i], xyz[pos_i], config.width, depths=config.depth,
                                        heights=config.height, scores=0.0, object_ids=-1)
    grasps = grasps.transformed(np.linalg.inv(T))
    nan = np.full(len(pos_i), np.nan, np.float32)
    prov = empty_provenance(TOPDOWN_EXTRA)
    cells = seeds[seed_of[pos_i]]
    prov.update(sample_index=seed_of[pos_i], orientation_index=yaw_i, source=np.full(len(pos_i), SOURCE_RAW),
                antipodal_half=np.zeros(len(pos_i), bool), antipodal_full=np.zeros(len(pos_i), bool),
                gpg_width_raw=nan, object_width=nan.copy(), cell_ix=cells[:, 0], cell_iy=cells[:, 1],
                cell_iz=cells[:, 2], level=level[pos_i])
    for k, dt in TOPDOWN_EXTRA.items():
        prov[k] = prov[k].astype(dt)
    return CandidateSet(grasps, prov)


def table_frame_from_plane(points: np.ndarray, *, distance: float = 0.005, iterations: int = 1000,
                           seed: int = 0) -> np.ndarray:
    """T_table_from_cloud from the dominant plane (RANSAC): z = plane normal towards the cloud origin
    (the camera), origin = the projection of the plane inliers' centroid. For clouds without a known pose."""
    o3d = load_open3d()

    pts = check_points(points)
    if len(pts) < 3:
        raise ValueError(f"table plane estimation needs >= 3 points, got {len(pts)}")
    o3d.utility.random.seed(int(seed))
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    (a, b, c, d), inliers = pcd.segment_plane(distance, 3, iterations)
    n = np.array([a, b, c], np.float64)
    scale = np.linalg.norm(n)
    n, d = n / scale, d / scale
    if d < 0:  # make the camera (origin) lie on the positive side: n . 0 + d > 0
        n, d = -n, -d
    centre = pts[inliers].mean(axis=0)
    centre = centre - (centre @ n + d) * n
    x = np.cross([0.0, 1.0, 0.0], n)
    if np.linalg.norm(x) < 1e-6:
        x = np.cross([1.0, 0.0, 0.0], n)
    x /= np.linalg.norm(x)
    y = np.cross(n, x)
    R = np.stack([x, y, n], axis=0)  # rows: table axes in cloud coordinates
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = -R @ centre
    return T
