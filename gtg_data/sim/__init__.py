"""Physics check of the labels on MuJoCo: scenes of GraspNet-layout frames (convex parts by CoACD,
cached), a parallel-jaw hand with the evaluator gripper's dimensions, the grasp trial protocol, the
`gtg-data simulate` run and the physics judge of the cell (docs/physics.md)."""

from gtg_data.sim.bodies import BodySpec, body_from_mesh
from gtg_data.sim.config import (
    DecompConfig,
    HandConfig,
    SimConfig,
    TrialConfig,
    WorldConfig,
    default_cache_dir,
)
from gtg_data.sim.decompose import Decomposition, decompose
from gtg_data.sim.frame import frame_bodies, grasps_to_world, world_from_frame
from gtg_data.sim.trial import OUTCOMES, TrialResult, run_trial
from gtg_data.sim.world import SimWorld

__all__ = [
    "BodySpec", "body_from_mesh", "DecompConfig", "HandConfig", "SimConfig", "TrialConfig", "WorldConfig",
    "default_cache_dir", "Decomposition", "decompose", "frame_bodies", "grasps_to_world", "world_from_frame",
    "OUTCOMES", "TrialResult", "run_trial", "SimWorld",
]
