"""GtG 2.0 relabelling with the GraspNet evaluator's physics (paper sub:m4; graspnet.md §c.1-§c.5).

gripper model (TOML) -> collision/empty (vectorised point test or exact fcl) -> jaw contacts (ray casting)
-> exact mu_min and its grid value -> class and score (LabelResult).
"""

from gtg_data.labels.config import LabelConfig
from gtg_data.labels.contacts import min_friction, quantize_mu
from gtg_data.labels.gripper import Box, Gripper, Rule, gripper_for, gripper_from_dict, load_gripper
from gtg_data.labels.physics import Physics, assign_objects, grasp_physics
from gtg_data.labels.relabel import LabelResult, label_metadata, relabel, scores_from_mu
from gtg_data.labels.scene import SceneModel, TableConfig, table_points

__all__ = [
    "Box",
    "Gripper",
    "LabelConfig",
    "LabelResult",
    "Physics",
    "Rule",
    "SceneModel",
    "TableConfig",
    "assign_objects",
    "grasp_physics",
    "gripper_for",
    "gripper_from_dict",
    "label_metadata",
    "load_gripper",
    "min_friction",
    "quantize_mu",
    "relabel",
    "scores_from_mu",
    "table_points",
]
