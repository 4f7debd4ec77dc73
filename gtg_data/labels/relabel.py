"""GtG 2.0 relabelling (paper sub:m4) with the GraspNet evaluator's physics.

collision or empty -> -1.0 (CLASS_COLLISION); collision-free but not force closure within mu <= mu_max ->
-0.5 (CLASS_LOW_QUALITY); otherwise a score in [0, 1]: 1 at the smallest grid friction, falling linearly to
0 at mu_max. With quantize=True, mu_q = smallest grid value >= mu_min and
score = (mu_max - mu_q) / (mu_max - mu_grid[0]); with quantize=False mu_min itself is used (clipped to [0,1]).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gtg_data.config import to_dict
from gtg_data.grasp import COL_WIDTH, GraspArray
from gtg_data.label_classes import (
    CLASS_COLLISION,
    CLASS_FEASIBLE,
    CLASS_LOW_QUALITY,
    SCORE_COLLISION,
    SCORE_LOW_QUALITY,
)
from gtg_data.labels.config import LabelConfig
from gtg_data.labels.contacts import quantize_mu
from gtg_data.labels.gripper import Gripper, gripper_for
from gtg_data.labels.physics import grasp_physics
from gtg_data.labels.scene import SceneModel


@dataclass(frozen=True, kw_only=True)
class LabelResult:
    """Labels of N grasps (numpy, length N)."""

    score: np.ndarray  # float32: -1, -0.5 or [0, 1]
    cls: np.ndarray  # int8: CLASS_COLLISION / CLASS_LOW_QUALITY / CLASS_FEASIBLE
    mu_min: np.ndarray  # float32: exact minimum friction for force closure, inf when none (or empty)
    collision: np.ndarray  # bool: a gripper box holds a scene point (or exact mesh collision)
    empty: np.ndarray  # bool: too few points between the jaws
    object_id: np.ndarray  # int32: assigned object id, -1 when the scene has none
    part: np.ndarray  # int8: index of the first colliding gripper box, -1 none

    def __len__(self) -> int:
        return len(self.score)

    def to_dict(self) -> dict[str, np.ndarray]:
        return {k: getattr(self, k) for k in ("score", "cls", "mu_min", "collision", "empty", "object_id", "part")}


def scores_from_mu(mu_min: np.ndarray, config: LabelConfig) -> np.ndarray:
    """Feasible score in [0, 1] or SCORE_LOW_QUALITY for collision-free grasps with exact mu_min."""
    grid = np.asarray(config.mu_grid, np.float64)
    span = config.mu_max - grid[0]
    mu_q = quantize_mu(mu_min, grid)
    feasible = mu_q > 0
    if config.quantize:
        s = (config.mu_max - mu_q) / span
    else:
        s = np.clip((config.mu_max - np.asarray(mu_min, np.float64)) / span, 0.0, 1.0)
    return np.where(feasible, s, SCORE_LOW_QUALITY)


def clip_widths(grasps: GraspArray, max_width: float | None) -> GraspArray:
    if max_width is None:
        return grasps
    a = grasps.array.copy()
    a[:, COL_WIDTH] = np.clip(a[:, COL_WIDTH], 0.0, max_width)
    return GraspArray(a)


def relabel(
    grasps: GraspArray,
    scene: SceneModel,
    config: LabelConfig = LabelConfig(),
    *,
    gripper: Gripper | None = None,
) -> LabelResult:
    """GtG 2.0 labels of `grasps` (camera frame of `scene`) with the gripper model `config.gripper`.

    `gripper`: that gripper already loaded (load_gripper(config.gripper)), so a caller labelling many
    batches reads its file once; ValueError when it is not the gripper config.gripper names
    (labels.gripper.gripper_for).
    """
    grip = gripper_for(config.gripper, gripper)
    g = clip_widths(grasps if isinstance(grasps, GraspArray) else GraspArray(grasps), config.max_width)
    ph = grasp_physics(
        g, scene, grip,
        assign=config.assign,
        empty_points=config.empty_points,
        contact_at_fingertip=config.contact_at_fingertip,
        collision_mode=config.collision_mode,
        chunk=config.chunk,
        contacts=config.contacts,
        sdf_config=config.sdf,
    )
    bad = ph.collision | ph.empty
    score = np.where(bad, SCORE_COLLISION, scores_from_mu(ph.mu_min, config))
    cls = np.where(bad, CLASS_COLLISION, np.where(score < 0, CLASS_LOW_QUALITY, CLASS_FEASIBLE)).astype(np.int8)
    mu = np.where(ph.empty, np.inf, ph.mu_min)
    obj = np.where(ph.object_index >= 0, scene.object_ids[np.maximum(ph.object_index, 0)] if len(scene) else -1, -1)
    return LabelResult(
        score=score.astype(np.float32),
        cls=cls,
        mu_min=mu.astype(np.float32),
        collision=ph.collision,
        empty=ph.empty,
        object_id=obj.astype(np.int32),
        part=ph.part.astype(np.int8),
    )


def label_metadata(config: LabelConfig, *, gripper: Gripper | None = None, scene: SceneModel | None = None) -> dict:
    """Metadata to store beside labels: the resolved config, the gripper's name, source file and digest, the
    contact model and (given a scene, contacts="sdf") the content hash of each object's SDF."""
    grip = gripper_for(config.gripper, gripper)
    out = {"label_config": to_dict(config),
           "gripper": {"name": grip.name, "source": grip.source, "digest": grip.digest},
           "contacts": config.contacts}
    if scene is not None and config.contacts == "sdf":
        out["sdf_hashes"] = {str(k): v for k, v in scene.sdf_hashes().items()}
    return out
