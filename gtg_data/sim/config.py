"""Parameters of the physics check (MuJoCo): hand, world, trial protocol and convex decomposition.

Every number is a dataclass field. The hand's sizes default to the GraspNet evaluator's gripper
(graspnet.md §c.3: finger thickness 0.01 along the closing axis, height 0.02, fingers from the palm face
at x = -0.02 to the fingertips at x = depth, palm -0.03 < x < -0.02 spanning the opening plus both
fingers); the rest are design choices (the paper has no physics simulation) documented in docs/physics.md.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path


@dataclass(frozen=True, kw_only=True)
class HandConfig:
    """Parallel-jaw hand with the evaluator gripper's dimensions, fingers on force-limited slide joints."""

    finger_width: float = 0.01  # finger thickness along the closing axis y (evaluator finger_width)
    height: float = 0.02  # finger and palm extent along z (evaluator height)
    depth_base: float = 0.02  # fingers start at x = -depth_base (the palm face); they end at x = grasp depth
    palm_thickness: float = 0.01  # palm -0.03 < x < -0.02 (evaluator "bottom" box)
    stem_length: float = 0.0  # optional wrist stem behind the palm (0: none, as the evaluator; 0.04: full_body)
    grip_force: float = 20.0  # N, force limit of each finger's position controller (the set grip force)
    finger_kp: float = 2000.0  # N/m, finger position gain; the target overshoots by 1.5 grip_force / kp
    finger_kv: float = 40.0  # N s/m, finger damping
    finger_mass: float = 0.05  # kg per finger
    hand_mass: float = 0.4  # kg, palm + wrist (gravity compensated: the wrist carries the hand)
    wrist_kp: float = 20000.0  # N/m, wrist position gain per axis (free-floating wrist, 3 actuated slides)
    wrist_kv: float = 600.0  # N s/m, wrist damping
    max_opening: float = 0.1  # widths are clipped to [0, max_opening] like the evaluator (max_width 0.1)
    coupled: bool = False  # True: the fingers mirror each other (an equality constraint, like a parallel-jaw
    # gripper's linkage), so a gripped object cannot drift along the closing axis; False: each finger has its own
    # force limit. Measured on 240 calibration trials: the same success verdict on 235 (docs/physics.md)
    coupling_solref: tuple[float, float] = (0.004, 1.0)  # coupling constraint stiffness (as the contacts)

    def __post_init__(self):
        for name in ("finger_width", "height", "depth_base", "palm_thickness", "grip_force", "finger_kp",
                     "finger_mass", "hand_mass", "wrist_kp", "max_opening"):
            if not getattr(self, name) > 0:
                raise ValueError(f"HandConfig.{name} must be > 0, got {getattr(self, name)}")
        if self.stem_length < 0:
            raise ValueError(f"HandConfig.stem_length must be >= 0, got {self.stem_length}")
        if not self.coupling_solref[0] > 0:
            raise ValueError(f"HandConfig.coupling_solref time constant must be > 0, got {self.coupling_solref}")


@dataclass(frozen=True, kw_only=True)
class WorldConfig:
    """MuJoCo world: solver, contact model, table and object material."""

    timestep: float = 0.002  # s
    integrator: str = "implicitfast"  # MuJoCo integrator; implicit in the actuators' damping (stiff wrist gains)
    density: float = 500.0  # kg/m^3, object mass = volume x density (household objects: ~200-1000)
    torsional_friction: float = 0.005  # MuJoCo torsional coefficient of finger contacts (soft fingers, condim 4)
    rolling_friction: float = 0.0001  # rolling coefficient
    solref: tuple[float, float] = (0.004, 1.0)  # contact time constant (>= 2 timesteps) and damping ratio
    solimp: tuple[float, float, float] = (0.95, 0.99, 0.001)  # contact impedance (stiff, little penetration)
    impratio: float = 10.0  # friction-to-normal impedance ratio of elliptic cones (MuJoCo's advice for grasping)
    cone: str = "elliptic"  # friction cone: "elliptic" or "pyramidal"
    multiccd: bool = True  # several contact points between flat convex faces (finger pad on a box face)
    iterations: int = 50  # solver iterations
    sleep: bool = True  # MuJoCo sleeping: objects at rest cost nothing until something touches them (~10x faster)
    sleep_tolerance: float = 0.001  # velocity below which a body may fall asleep (MuJoCo's default)
    table_half_size: float = 0.5  # table spans x, y in [-0.5, 0.5] of the table frame (evaluator's table)
    table_thickness: float = 0.05  # slab below the top (evaluator's table)
    settle_time: float = 0.3  # s the scene settles (hand parked) before the trials, once per friction
    park_height: float = 0.6  # m above the table where the hand waits while the scene settles

    def __post_init__(self):
        if self.cone not in ("elliptic", "pyramidal"):
            raise ValueError(f"WorldConfig.cone must be 'elliptic' or 'pyramidal', got {self.cone!r}")
        if not self.timestep > 0 or not self.density > 0:
            raise ValueError("WorldConfig.timestep and density must be > 0")
        if self.solref[0] < 2 * self.timestep:
            raise ValueError(f"WorldConfig.solref time constant {self.solref[0]} must be >= 2 x timestep "
                             f"({2 * self.timestep}) for a stable contact")


@dataclass(frozen=True, kw_only=True)
class TrialConfig:
    """One grasp trial: approach along the grasp's approach axis, close, lift, hold, optionally shake."""

    backoff: float = 0.05  # m, the open hand starts this far behind the grasp pose along the approach axis
    approach_time: float = 0.25  # s to move in
    close_time: float = 0.2  # s over which the finger targets close
    grip_settle_time: float = 0.1  # s holding the grip before the lift
    lift: float = 0.10  # m, lift height (world z, against gravity)
    lift_time: float = 0.3  # s
    hold_time: float = 0.3  # s holding the object up
    shake: bool = False  # shake after the hold
    shake_amplitude: float = 0.02  # m, horizontal shake amplitude (world x, then y)
    shake_frequency: float = 3.0  # Hz
    shake_cycles: int = 2  # cycles per axis
    control_period: int = 5  # physics steps per control update / contact check
    approach_penetration: float = 0.002  # m, a hand contact deeper than this before the jaws close = collision
    approach_force: float = 2.0  # N, a hand contact pushing harder than this before the jaws close = collision
    max_slip: float = 0.02  # m, success needs the object to rise at least lift - max_slip
    pose_noise_translation: float = 0.0  # m, sigma of a seeded perturbation of the grasp position (0: exact)
    pose_noise_rotation_deg: float = 0.0  # deg, sigma of a seeded rotation perturbation (0: exact)

    def __post_init__(self):
        for name in ("approach_time", "close_time", "lift", "lift_time"):
            if not getattr(self, name) > 0:
                raise ValueError(f"TrialConfig.{name} must be > 0, got {getattr(self, name)}")
        if self.backoff < 0 or self.hold_time < 0 or self.grip_settle_time < 0:
            raise ValueError("TrialConfig.backoff, hold_time and grip_settle_time must be >= 0")
        if int(self.control_period) < 1:
            raise ValueError(f"TrialConfig.control_period must be >= 1, got {self.control_period}")
        if not 0 <= self.max_slip < self.lift:
            raise ValueError(f"TrialConfig.max_slip must be in [0, lift), got {self.max_slip}")


def default_cache_dir() -> Path:
    """Where convex decompositions are cached: $GTG_SIM_CACHE, else $XDG_CACHE_HOME/gtg-data/coacd,
    else ~/.cache/gtg-data/coacd. Outside every GraspNet root on purpose: pipeline stages never write into
    an input root; the cache is keyed by mesh content, so one cache serves every root."""
    env = os.environ.get("GTG_SIM_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "gtg-data" / "coacd"


@dataclass(frozen=True, kw_only=True)
class DecompConfig:
    """Convex decomposition of object meshes (CoACD), cached by mesh content hash."""

    method: str = "coacd"  # "coacd": decompose non-convex meshes; "hull": every object is its convex hull (fast, coarse)
    convex_ratio: float = 0.97  # mesh volume / hull volume at or above this: the hull alone (no CoACD run)
    threshold: float = 0.05  # CoACD concavity threshold (CoACD default)
    max_convex_hull: int = 16  # most parts per object (-1: unlimited); bounds the contact cost per object
    preprocess_mode: str = "auto"  # CoACD manifold preprocessing: "auto", "on", "off"
    resolution: int = 1000  # CoACD sampling resolution (CoACD default 2000; halved for speed)
    preprocess_resolution: int = 30  # CoACD manifold preprocessing resolution (CoACD default 50)
    mcts_iterations: int = 60  # CoACD tree-search iterations (CoACD default 150; ~4x faster, parts as good for grasping)
    mcts_nodes: int = 10  # CoACD tree-search nodes (CoACD default 20)
    max_ch_vertex: int = 64  # vertices per hull (CoACD default 256; fewer = faster contacts)
    seed: int = 0  # CoACD seed (deterministic decomposition)
    cache_dir: str | None = None  # None: default_cache_dir(); "" disables the disk cache

    def __post_init__(self):
        if self.method not in ("coacd", "hull"):
            raise ValueError(f"DecompConfig.method must be 'coacd' or 'hull', got {self.method!r}")

    def resolved_cache_dir(self) -> Path | None:
        if self.cache_dir == "":
            return None
        return Path(self.cache_dir) if self.cache_dir else default_cache_dir()


@dataclass(frozen=True, kw_only=True)
class SimConfig:
    """Everything that defines a physics check run (written into sim outputs)."""

    hand: HandConfig = field(default_factory=HandConfig)
    world: WorldConfig = field(default_factory=WorldConfig)
    trial: TrialConfig = field(default_factory=TrialConfig)
    decomp: DecompConfig = field(default_factory=DecompConfig)
    frictions: tuple[float, ...] = (0.2, 0.4, 0.8, 1.2)  # friction per trial, compared with the mu grid

    def __post_init__(self):
        object.__setattr__(self, "frictions", tuple(float(x) for x in self.frictions))
        if not self.frictions or any(not f > 0 for f in self.frictions):
            raise ValueError(f"SimConfig.frictions must be positive values, got {self.frictions}")
