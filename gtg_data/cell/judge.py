"""The simulated outcome of a grasp: the relabeller's physics (gtg_data.labels) on the TRUE meshes.
Success = collision-free, not empty, and force closure within the feasible friction range (class feasible)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gtg_data.geometry import transform_points
from gtg_data.grasp import GraspArray
from gtg_data.label_classes import CLASS_FEASIBLE


@dataclass(frozen=True, kw_only=True)
class Judgement:
    success: bool
    reason: str
    object_id: int  # object the grasp acts on (-1 none)
    contact_width: float  # where the jaws stop: the object's extent along the closing axis (0 = nothing)
    label: dict  # cls, score, mu_min, collision, empty, part


def judge_grasp(grasp: GraspArray, scene, *, label_config=None, gripper=None) -> Judgement:
    """Relabel one grasp against the true scene (base frame) and turn it into an outcome.

    The gripper model is label_config.gripper (default LabelConfig(): the evaluator's). `gripper`: that
    gripper already loaded, or a gripper spec (name or TOML path) that then is the label config's gripper
    (the cell passes CellConfig.gripper); ValueError when a loaded gripper and label_config name two."""
    from gtg_data.labels import Gripper, LabelConfig, gripper_for, relabel

    if len(grasp) != 1:
        raise ValueError(f"judge_grasp expects one grasp, got {len(grasp)}")
    label_config = label_config or LabelConfig()
    if gripper is not None and not isinstance(gripper, Gripper):
        from gtg_data.config import override

        label_config = override(label_config, {"gripper": str(gripper)})
        gripper = None
    if len(scene) == 0:
        return Judgement(success=False, reason="empty scene", object_id=-1, contact_width=0.0, label={})
    grip = gripper_for(label_config.gripper, gripper)  # the packaged grippers are cached; a TOML path is read here
    r = relabel(grasp, scene.scene_model(), label_config, gripper=grip)
    cls, coll, empty = int(r.cls[0]), bool(r.collision[0]), bool(r.empty[0])
    mu = float(r.mu_min[0])
    oid = int(r.object_id[0])
    part = int(r.part[0])
    label = {"cls": cls, "score": float(r.score[0]), "mu_min": mu if np.isfinite(mu) else None,
             "collision": coll, "empty": empty, "part": part}
    if coll:
        names = grip.part_names
        where = names[part] if 0 <= part < len(names) else "gripper"
        return Judgement(success=False, reason=f"collision ({where})", object_id=oid, contact_width=0.0, label=label)
    if empty:
        return Judgement(success=False, reason="empty (no object between the jaws)", object_id=oid, contact_width=0.0,
                         label=label)
    if cls != CLASS_FEASIBLE:
        reason = f"no force closure (mu_min {mu:.2f})" if np.isfinite(mu) else "no force closure"
        return Judgement(success=False, reason=reason, object_id=oid, contact_width=0.0, label=label)
    obj = next(o for o in scene.objects if o.object_id == oid)
    y = grasp.rotations[0][:, 1].astype(np.float64)
    v = transform_points(obj.pose, obj.mesh.vertices) @ y
    width = float(min(v.max() - v.min(), float(grasp.widths[0])))
    return Judgement(success=True, reason="success", object_id=oid, contact_width=width, label=label)
