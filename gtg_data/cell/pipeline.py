"""One attempt's perception and decision, shared by the live cell and the replay (so a replay with the
same scorer reproduces the logged choice): capture -> base-frame cloud -> 4-DoF candidates ->
executability (Delta IK + yaw) -> scores -> best executable grasp."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from gtg_data.capture.base import Capture
from gtg_data.capture.cloud import CloudProcessConfig, process_capture
from gtg_data.grasp import GraspArray
from gtg_data.robot.delta import DeltaGeometry
from gtg_data.robot.plan import ToolConfig, executable_mask, grasp_yaw


@dataclass(frozen=True, kw_only=True)
class PolicyConfig:
    """How the best grasp is picked [design choices; the paper: 'the grasp with the highest score']."""

    max_candidates: int = 20000  # score at most this many executable candidates (seeded random subset; GtG 1.0's cap)
    exclude_failed_radius: float = 0.01  # skip candidates within this distance (m) of a grasp that already
    exclude_failed_yaw_deg: float = 1.0  #   failed in this scene with the same yaw (+- this), so a static
    #   scene does not make the robot repeat the same failure forever


@dataclass(frozen=True, kw_only=True)
class AttemptPlan:
    cloud: np.ndarray  # (P,3) processed base-frame cloud
    grasps: GraspArray  # all generated candidates (base frame)
    scores: np.ndarray  # (N,) float32, NaN where not scored (not executable, excluded or subsampled away)
    executable: np.ndarray  # (N,) bool, IK-feasible top-down grasps
    chosen_index: int  # -1 when no candidate is executable
    meta: dict = field(default_factory=dict)

    @property
    def chosen(self) -> GraspArray | None:
        return None if self.chosen_index < 0 else self.grasps[self.chosen_index]


def table_from_base(table_z: float) -> np.ndarray:
    """T_table<-base for a table top at height table_z in the base frame (table z up)."""
    T = np.eye(4)
    T[2, 3] = -float(table_z)
    return T


def near_failed(grasps: GraspArray, failed: np.ndarray, policy: PolicyConfig) -> np.ndarray:
    """(N,) bool: the candidate repeats an earlier failed grasp (same yaw, translation within the radius)."""
    failed = np.asarray(failed, np.float32).reshape(-1, 17)
    if len(failed) == 0 or len(grasps) == 0 or policy.exclude_failed_radius <= 0:
        return np.zeros(len(grasps), bool)
    fg = GraspArray(failed)
    d = np.linalg.norm(grasps.translations[:, None, :].astype(np.float64) - fg.translations[None].astype(np.float64), axis=2)
    dy = np.abs(((grasp_yaw(grasps)[:, None] - grasp_yaw(fg)[None]) + np.pi / 2) % np.pi - np.pi / 2)
    return ((d <= policy.exclude_failed_radius) & (dy <= np.deg2rad(policy.exclude_failed_yaw_deg))).any(axis=1)


def plan_attempt(capture: Capture, *, scorer, table_z: float, cloud_config: CloudProcessConfig,
                 topdown_config, geometry: DeltaGeometry, tool: ToolConfig, policy: PolicyConfig,
                 failed: np.ndarray | None = None, seed: int = 0) -> AttemptPlan:
    """Perception + choice for one capture (deterministic given capture, configs, failed grasps, seed)."""
    from gtg_data.candidates import generate_topdown

    cloud = process_capture(capture, config=cloud_config)
    cands = generate_topdown(cloud, table_from_base(table_z), topdown_config)
    grasps = cands.grasps
    executable = executable_mask(grasps, geometry=geometry, tool=tool)
    allowed = executable & ~near_failed(grasps, np.zeros((0, 17)) if failed is None else failed, policy)
    idx = np.nonzero(allowed)[0]
    if len(idx) > policy.max_candidates:
        rng = np.random.default_rng(seed)
        idx = np.sort(rng.choice(idx, policy.max_candidates, replace=False))
    scores = np.full(len(grasps), np.nan, np.float32)
    if len(idx):
        scores[idx] = scorer.score(cloud, grasps[idx])
    chosen = choose(scores)
    return AttemptPlan(cloud=cloud, grasps=grasps, scores=scores, executable=executable, chosen_index=chosen,
                       meta={"generated": len(grasps), "executable": int(executable.sum()), "scored": len(idx)})


def choose(scores: np.ndarray) -> int:
    """Index of the highest finite score (first one on ties), -1 when nothing was scored."""
    s = np.where(np.isfinite(scores), scores, -np.inf)
    if len(s) == 0 or not np.isfinite(s).any():
        return -1
    return int(np.argmax(s))
