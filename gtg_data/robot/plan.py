"""Joint-space plan of a top-down grasp for the Delta robot + yaw gripper (robot.md §4 "4th DoF").

A grasp in GraspNet form (approach = column 0 of R pointing straight down in the robot base frame,
closing axis = column 1) becomes five waypoints: above, descend, close, lift, place (then open).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from gtg_data.grasp import GraspArray
from gtg_data.robot.delta import DeltaGeometry, ReachabilityError, describe_failure, inverse_kinematics


@dataclass(frozen=True, kw_only=True)
class ToolConfig:
    """Gripper mounting and motion parameters of the cell (metres, degrees) [design choices: not published]."""

    tip_length: float = 0.12  # L_tip: effector centre to fingertips along -z (robot.md §4)
    yaw_offset_deg: float = 0.0  # gripper mounting offset subtracted from the grasp yaw (robot.md §4)
    yaw_min_deg: float = -90.0  # yaw joint range; a parallel gripper is 180-deg symmetric so
    yaw_max_deg: float = 90.0  #   every grasp yaw folds into [-90, 90)
    max_width: float = 0.10  # opening of the gripper (paper: fixed 10 cm width)
    approach_height: float = 0.08  # pre-grasp offset above the grasp, along +z
    lift_height: float = 0.10  # lift after closing, along +z
    place_xyz: tuple[float, float, float] = (0.0, 0.20, -0.35)  # effector target above the container
    topdown_tolerance_deg: float = 5.0  # max angle between the approach and -z for a grasp to be executable

    def __post_init__(self):
        if self.tip_length <= 0 or self.max_width <= 0:
            raise ValueError("ToolConfig.tip_length and max_width must be > 0")
        if not self.yaw_min_deg < self.yaw_max_deg:
            raise ValueError("ToolConfig.yaw_min_deg must be < yaw_max_deg")


WAYPOINT_NAMES = ("above", "descend", "close", "lift", "place")


@dataclass(frozen=True, kw_only=True)
class GraspPlan:
    """Waypoints of one grasp execution: Cartesian effector targets and their joint angles."""

    names: tuple[str, ...]
    xyz: np.ndarray  # (W,3) effector centre targets, base frame
    theta: np.ndarray  # (W,3) joint angles, rad
    yaw: np.ndarray  # (W,) gripper yaw command, rad
    gripper_closed: np.ndarray  # (W,) bool: gripper state to hold at that waypoint
    grasp_yaw: float = 0.0  # yaw of the grasp's closing axis, rad, before folding
    meta: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {
            "names": list(self.names),
            "xyz": self.xyz.tolist(),
            "theta_deg": np.rad2deg(self.theta).tolist(),
            "yaw_deg": np.rad2deg(self.yaw).tolist(),
            "gripper_closed": self.gripper_closed.tolist(),
        }


def grasp_yaw(grasps: GraspArray) -> np.ndarray:
    """Yaw (N,) rad of each grasp's closing axis y = (cos psi, sin psi, 0) about the base z axis."""
    R = grasps.rotations.astype(np.float64)
    return np.arctan2(R[:, 1, 1], R[:, 0, 1])


def yaw_command(psi: np.ndarray, *, tool: ToolConfig = ToolConfig()) -> np.ndarray:
    """Fold the grasp yaw into [-90, 90) deg (180-deg symmetric jaws) and subtract the mounting offset."""
    half = np.pi
    folded = (np.asarray(psi, np.float64) + half / 2) % half - half / 2
    return folded - np.deg2rad(tool.yaw_offset_deg)


def effector_targets(grasps: GraspArray, *, tool: ToolConfig = ToolConfig()) -> np.ndarray:
    """(N,3) effector-centre targets: t + (L_tip - depth) z (fingertips at t - depth z, robot.md §4)."""
    t = grasps.translations.astype(np.float64)
    out = t.copy()
    out[:, 2] += tool.tip_length - grasps.depths.astype(np.float64)
    return out


def is_topdown(grasps: GraspArray, *, tool: ToolConfig = ToolConfig()) -> np.ndarray:
    """(N,) bool: approach within topdown_tolerance_deg of straight down."""
    a = grasps.approaches.astype(np.float64)
    cosang = -a[:, 2] / np.maximum(np.linalg.norm(a, axis=1), 1e-12)
    return cosang >= np.cos(np.deg2rad(tool.topdown_tolerance_deg))


def _waypoint_xyz(targets: np.ndarray, tool: ToolConfig) -> np.ndarray:
    """(N, W, 3) Cartesian waypoints for (N,3) grasp effector targets."""
    n = len(targets)
    up = np.array([0.0, 0.0, 1.0])
    above = targets + tool.approach_height * up
    lift = targets + tool.lift_height * up
    place = np.broadcast_to(np.asarray(tool.place_xyz, np.float64), (n, 3))
    return np.stack([above, targets, targets, lift, place], axis=1)


def executable_mask(grasps: GraspArray, *, geometry: DeltaGeometry = DeltaGeometry(), tool: ToolConfig = ToolConfig()):
    """(N,) bool: top-down, width within the gripper, and every waypoint IK-feasible within limits (vectorised)."""
    n = len(grasps)
    if n == 0:
        return np.zeros(0, bool)
    wp = _waypoint_xyz(effector_targets(grasps, tool=tool), tool)
    ok = inverse_kinematics(wp.reshape(-1, 3), geometry=geometry).ok.reshape(n, -1).all(axis=1)
    yaw = yaw_command(grasp_yaw(grasps), tool=tool)
    yaw_ok = (yaw >= np.deg2rad(tool.yaw_min_deg) - 1e-9) & (yaw <= np.deg2rad(tool.yaw_max_deg) + 1e-9)
    return ok & yaw_ok & is_topdown(grasps, tool=tool) & (grasps.widths <= tool.max_width + 1e-6)


def plan_topdown_grasp(grasp: GraspArray, *, geometry: DeltaGeometry = DeltaGeometry(), tool: ToolConfig = ToolConfig()):
    """Plan for one grasp (a GraspArray of length 1); ReachabilityError names the waypoint and joint that fail."""
    if len(grasp) != 1:
        raise ValueError(f"plan_topdown_grasp expects exactly one grasp, got {len(grasp)}")
    if not is_topdown(grasp, tool=tool)[0]:
        a = grasp.approaches[0]
        raise ReachabilityError(grasp.translations[0], f"approach {np.round(a, 3).tolist()} is not top-down "
                                f"(tolerance {tool.topdown_tolerance_deg} deg): the 4-DoF cell cannot tilt")
    if grasp.widths[0] > tool.max_width + 1e-6:
        raise ReachabilityError(grasp.translations[0], f"width {grasp.widths[0]:.3f} m exceeds the gripper opening {tool.max_width} m")
    xyz = _waypoint_xyz(effector_targets(grasp, tool=tool), tool)[0]
    res = inverse_kinematics(xyz, geometry=geometry)
    for i, name in enumerate(WAYPOINT_NAMES):
        if not res.ok[i]:
            raise ReachabilityError(xyz[i], f"waypoint '{name}': {describe_failure(res, i, geometry)}")
    psi = float(grasp_yaw(grasp)[0])
    yaw = float(yaw_command(np.array([psi]), tool=tool)[0])
    if not np.deg2rad(tool.yaw_min_deg) - 1e-9 <= yaw <= np.deg2rad(tool.yaw_max_deg) + 1e-9:
        raise ReachabilityError(xyz[1], f"yaw joint {np.rad2deg(yaw):.1f} deg outside [{tool.yaw_min_deg}, {tool.yaw_max_deg}] deg")
    return GraspPlan(
        names=WAYPOINT_NAMES,
        xyz=xyz,
        theta=res.theta,
        yaw=np.full(len(WAYPOINT_NAMES), yaw),
        gripper_closed=np.array([False, False, True, True, True]),
        grasp_yaw=psi,
    )
