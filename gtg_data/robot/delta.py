"""Closed-form kinematics of a 3-DoF Delta parallel robot (robot.md §4), vectorised over many points.

Conventions (robot.md §4): base frame at the centre of the fixed triangle, z up, effector below (z < 0);
arm i sits at azimuth phi_i = 0, 120, 240 deg and arm 1 points along -y; a joint angle theta > 0 means
the upper arm is rotated below the horizontal. Angles are radians unless a name ends in `_deg`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gtg_data.errors import ReachabilityError

ARM_AZIMUTHS = np.deg2rad([0.0, 120.0, 240.0])  # robot.md §4: arms at 0, 120, 240 deg


@dataclass(frozen=True, kw_only=True)
class DeltaGeometry:
    """Link lengths and joint limits of the Delta robot (metres, degrees).

    Defaults: the Trossen-forum tutorial geometry of robot.md §4 (its checked numeric example); the
    GtG 2.0 robot's own dimensions are not public.
    """

    f: float = 0.4573  # side of the fixed base triangle (robot.md §4 example)
    e: float = 0.115  # side of the moving effector triangle
    rf: float = 0.112  # upper (motor-driven) arm length
    re: float = 0.232  # forearm (parallelogram) length
    theta_min_deg: float = -40.0  # motor lower limit (robot.md §4 workspace example)
    theta_max_deg: float = 90.0  # motor upper limit

    def __post_init__(self):
        for name in ("f", "e", "rf", "re"):
            if not getattr(self, name) > 0:
                raise ValueError(f"DeltaGeometry.{name} must be > 0, got {getattr(self, name)}")
        if not self.theta_min_deg < self.theta_max_deg:
            raise ValueError(
                f"DeltaGeometry joint limits: theta_min_deg {self.theta_min_deg} must be < theta_max_deg {self.theta_max_deg}"
            )

    @property
    def base_radius(self) -> float:
        """R_b = f / (2 sqrt 3): distance from the base centre to each motor axis."""
        return self.f / (2.0 * np.sqrt(3.0))

    @property
    def effector_radius(self) -> float:
        """R_e = e / (2 sqrt 3): distance from the effector centre to each ball-joint line."""
        return self.e / (2.0 * np.sqrt(3.0))

    def scaled(self, s: float) -> DeltaGeometry:
        """The same robot with every length multiplied by s (joint limits unchanged)."""
        return DeltaGeometry(f=self.f * s, e=self.e * s, rf=self.rf * s, re=self.re * s, theta_min_deg=self.theta_min_deg, theta_max_deg=self.theta_max_deg)


@dataclass(frozen=True, kw_only=True)
class IKResult:
    """Batched inverse kinematics: angles (N,3) rad (NaN where unreachable) and per-arm failure reasons."""

    theta: np.ndarray  # (N, 3) joint angles, radians; NaN where no solution
    reachable: np.ndarray  # (N, 3) bool: the arm's closure equation has a real root
    within_limits: np.ndarray  # (N, 3) bool: root inside [theta_min, theta_max]

    @property
    def ok(self) -> np.ndarray:
        """(N,) bool: every arm reachable and within its joint limits."""
        return (self.reachable & self.within_limits).all(axis=1)


def _rotate_into_arms(points: np.ndarray):
    """(N,3) -> x', y', z per arm, each (N,3): the target seen from each arm's frame."""
    c, s = np.cos(ARM_AZIMUTHS), np.sin(ARM_AZIMUTHS)
    x, y, z = points[:, 0:1], points[:, 1:2], points[:, 2:3]
    xp = x * c + y * s
    yp = -x * s + y * c
    return xp, yp, np.broadcast_to(z, xp.shape)


def inverse_kinematics(points, *, geometry: DeltaGeometry = DeltaGeometry()) -> IKResult:
    """Joint angles for effector-centre targets (N,3) in the base frame (robot.md §4 closed form).

    Per arm: A cos(theta) + B sin(theta) = C; theta = atan2(B, A) +- arccos(C / sqrt(A^2 + B^2)), the root
    with the elbow outward (larger cos theta) is kept.
    """
    pts = np.asarray(points, np.float64).reshape(-1, 3)
    g = geometry
    xp, yp, zp = _rotate_into_arms(pts)
    a = yp - g.effector_radius + g.base_radius
    A = 2.0 * a * g.rf
    B = 2.0 * zp * g.rf
    C = g.re**2 - g.rf**2 - xp**2 - a**2 - zp**2
    norm = np.sqrt(A * A + B * B)
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = C / norm
    reachable = np.isfinite(ratio) & (np.abs(ratio) <= 1.0)
    base = np.arctan2(B, A)
    delta = np.arccos(np.clip(ratio, -1.0, 1.0))
    t1, t2 = base + delta, base - delta
    theta = np.where(np.cos(t1) >= np.cos(t2), t1, t2)
    theta = (theta + np.pi) % (2 * np.pi) - np.pi  # wrap into [-pi, pi)
    theta = np.where(reachable, theta, np.nan)
    lo, hi = np.deg2rad(g.theta_min_deg), np.deg2rad(g.theta_max_deg)
    within = reachable & (theta >= lo - 1e-12) & (theta <= hi + 1e-12)
    return IKResult(theta=theta, reachable=reachable, within_limits=within)


def forward_kinematics(theta, *, geometry: DeltaGeometry = DeltaGeometry()):
    """Effector centres (N,3) for joint angles (N,3) rad, and an (N,) bool mask of assemblable poses.

    Sphere intersection of robot.md §4: the three elbow spheres (shifted inward by R_e) of radius r_e;
    the root with the lower z is kept. Rows with no real intersection are NaN.
    """
    th = np.asarray(theta, np.float64).reshape(-1, 3)
    g = geometry
    centres = elbow_sphere_centres(th, geometry=g)  # (N, 3 arms, 3)
    c1, c2, c3 = centres[:, 0], centres[:, 1], centres[:, 2]
    n1, n2 = c2 - c1, c3 - c1
    rhs1 = 0.5 * (np.sum(c2 * c2, 1) - np.sum(c1 * c1, 1))
    rhs2 = 0.5 * (np.sum(c3 * c3, 1) - np.sum(c1 * c1, 1))
    n = np.cross(n1, n2)
    nn = np.sum(n * n, 1)
    # point on the line of the two planes n1.p = rhs1, n2.p = rhs2 closest to the origin
    p0 = (np.cross(n2, n) * rhs1[:, None] + np.cross(n, n1) * rhs2[:, None]) / nn[:, None]
    d = p0 - c1
    qa = nn
    qb = 2.0 * np.sum(n * d, 1)
    qc = np.sum(d * d, 1) - g.re**2
    disc = qb * qb - 4 * qa * qc
    ok = (disc >= 0) & (nn > 1e-18)
    sq = np.sqrt(np.where(ok, disc, 0.0))
    s1 = (-qb + sq) / (2 * qa)
    s2 = (-qb - sq) / (2 * qa)
    pa = p0 + s1[:, None] * n
    pb = p0 + s2[:, None] * n
    p = np.where((pa[:, 2] <= pb[:, 2])[:, None], pa, pb)
    p[~ok] = np.nan
    return p, ok


def elbow_sphere_centres(theta, *, geometry: DeltaGeometry = DeltaGeometry()) -> np.ndarray:
    """(N, 3 arms, 3) centres c_i of robot.md §4 FK (elbows shifted inward by R_e)."""
    th = np.asarray(theta, np.float64).reshape(-1, 3)
    ya = -geometry.base_radius - geometry.rf * np.cos(th) + geometry.effector_radius
    s, c = np.sin(ARM_AZIMUTHS), np.cos(ARM_AZIMUTHS)
    return np.stack([-ya * s, ya * c, -geometry.rf * np.sin(th)], axis=2)


def solve_ik_checked(points, *, geometry: DeltaGeometry = DeltaGeometry()) -> np.ndarray:
    """IK that refuses unreachable targets: returns (N,3) radians or raises ReachabilityError naming the arm."""
    pts = np.asarray(points, np.float64).reshape(-1, 3)
    res = inverse_kinematics(pts, geometry=geometry)
    bad = np.nonzero(~res.ok)[0]
    if len(bad):
        i = int(bad[0])
        raise ReachabilityError(pts[i], describe_failure(res, i, geometry))
    return res.theta


def describe_failure(res: IKResult, i: int, geometry: DeltaGeometry) -> str:
    """Human-readable reason why row i of an IK result is infeasible (first failing arm named)."""
    for arm in range(3):
        if not res.reachable[i, arm]:
            return f"outside the Delta workspace: arm {arm + 1} (theta{arm + 1}) cannot close its loop (forearm too short)"
        if not res.within_limits[i, arm]:
            deg = float(np.rad2deg(res.theta[i, arm]))
            return (
                f"joint theta{arm + 1} (arm {arm + 1}) = {deg:.2f} deg is outside its limits "
                f"[{geometry.theta_min_deg}, {geometry.theta_max_deg}] deg"
            )
    return "reachable"


def check_joint_limits(theta, *, geometry: DeltaGeometry = DeltaGeometry()) -> None:
    """Raise ReachabilityError when any joint of any row (N,3) rad is outside its limits."""
    th = np.asarray(theta, np.float64).reshape(-1, 3)
    lo, hi = np.deg2rad(geometry.theta_min_deg), np.deg2rad(geometry.theta_max_deg)
    bad = ~np.isfinite(th) | (th < lo - 1e-12) | (th > hi + 1e-12)
    if bad.any():
        i, arm = (int(v) for v in np.argwhere(bad)[0])
        raise ReachabilityError(
            np.rad2deg(th[i]),
            f"joint theta{arm + 1} (arm {arm + 1}) = {np.rad2deg(th[i, arm]):.2f} deg is outside its limits "
            f"[{geometry.theta_min_deg}, {geometry.theta_max_deg}] deg",
        )


def workspace_samples(*, geometry: DeltaGeometry = DeltaGeometry(), step: float = 0.01, z_range=None):
    """Grid points (M,3) reachable within the joint limits (robot.md §4: sample a grid, test IK + limits)."""
    g = geometry
    reach = g.base_radius + g.rf + g.re
    z_range = z_range or (-(g.rf + g.re) * 1.5, 0.0)
    xs = np.arange(-reach, reach + 1e-9, step)
    zs = np.arange(z_range[0], z_range[1] + 1e-9, step)
    X, Y, Z = np.meshgrid(xs, xs, zs, indexing="ij")
    pts = np.stack([X.ravel(), Y.ravel(), Z.ravel()], 1)
    return pts[inverse_kinematics(pts, geometry=g).ok]
