"""The evaluator's per-grasp physics on a SceneModel: object assignment, collision/empty, contacts, mu_min.

Contacts come from the object's signed distance grid as the evaluator finds them ("sdf", the default) or
from rays cast on the mesh ("mesh").

Shared by relabel() (GtG 2.0 labels) and the GraspNet AP evaluator, so both apply the same model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gtg_data.grasp import GraspArray
from gtg_data.labels.collision import count_points_compiled, count_points_reference
from gtg_data.labels.contacts import cast_jaws, min_friction
from gtg_data.labels.gripper import Gripper
from gtg_data.labels.scene import SceneModel


@dataclass(frozen=True, kw_only=True)
class Physics:
    """Per grasp: object index into the scene (-1 none), collision, empty, first colliding part, exact mu_min."""

    object_index: np.ndarray  # int64
    collision: np.ndarray  # bool
    empty: np.ndarray  # bool
    part: np.ndarray  # int8
    mu_min: np.ndarray  # float64, inf when no force closure is possible


def assign_objects(translations: np.ndarray, scene: SceneModel) -> np.ndarray:
    """Index of the object owning the model point nearest to each grasp point (no distance limit, §c.1 step 3)."""
    if len(scene) == 0:
        return np.full(len(translations), -1, np.int64)
    pts = np.concatenate(scene.object_points)
    owner = np.concatenate([np.full(len(p), i) for i, p in enumerate(scene.object_points)])
    from scipy.spatial import cKDTree

    _, nn = cKDTree(pts).query(np.asarray(translations, np.float64), k=1)
    return owner[nn].astype(np.int64)


def _index_from_column(grasps: GraspArray, scene: SceneModel) -> np.ndarray:
    """Scene index of each grasp's own object id column (ValueError naming unknown ids)."""
    ids = np.rint(grasps.object_ids).astype(np.int64)
    order = np.argsort(scene.object_ids)
    sorted_ids = scene.object_ids[order]
    pos = np.clip(np.searchsorted(sorted_ids, ids), 0, max(len(sorted_ids) - 1, 0))
    known = (sorted_ids[pos] == ids) if len(sorted_ids) else np.zeros(len(ids), bool)
    if not known.all():
        unknown = sorted(int(i) for i in np.unique(ids[~known]))
        raise ValueError(f"grasp object id(s) {unknown} are not in the scene {scene.object_ids.tolist()}")
    return order[pos].astype(np.int64)


def collision_and_empty(
    grasps: GraspArray,
    scene: SceneModel,
    gripper: Gripper,
    object_index: np.ndarray,
    *,
    empty_points: str = "all",
    chunk: int = 128,
    compiled: bool = True,
):
    """(collision, empty, part) of each grasp against all object points plus the table points.

    With the evaluator's workspace rule ("object_aabb") the points tested for a grasp of object i are those
    strictly inside object i's AABB grown by the gripper's margin; "reach" keeps every scene point.
    empty_points="object" counts only the assigned object's points between the jaws (switches quirk §c.8.5 off).
    compiled=False: the NumPy reference (per object, chunked), which the compiled kernel equals.
    """
    n = len(grasps)
    collision = np.zeros(n, bool)
    empty = np.ones(n, bool)
    part = np.full(n, -1, np.int8)
    if n == 0:
        return collision, empty, part
    pts, owner = scene.scene_points()
    aabbs = scene.object_aabbs() if len(scene) else None
    R, t = grasps.rotations, grasps.translations
    w, d, h = grasps.widths, grasps.depths, grasps.heights
    if compiled:
        sel = np.nonzero(object_index >= 0)[0]  # grasps without an object (an empty scene) stay empty
        if len(sel) == 0:
            return collision, empty, part
        k = object_index[sel]
        ws_lo = ws_hi = None
        if gripper.workspace_rule == "object_aabb":
            ws_lo = np.stack([aabbs[i, 0] - gripper.workspace_margin for i in range(len(aabbs))])[k]
            ws_hi = np.stack([aabbs[i, 1] + gripper.workspace_margin for i in range(len(aabbs))])[k]
        inner_k = None if empty_points == "all" else k
        c = count_points_compiled(R[sel], t[sel], w[sel], d[sel], h[sel], pts, gripper, ws_lo=ws_lo, ws_hi=ws_hi,
                                  owner=owner, inner_k=inner_k)
        col, emp = gripper.decide(c.n_collision, c.n_inner, w=w[sel], d=d[sel], h=h[sel])
        collision[sel], empty[sel], part[sel] = col, emp, np.where(col, c.part, -1)
        return collision, empty, part
    for k in np.unique(object_index):
        sel = np.nonzero(object_index == k)[0]
        if k < 0:  # no object at all in the scene: nothing to grasp
            continue
        if gripper.workspace_rule == "object_aabb":
            lo = aabbs[k, 0] - gripper.workspace_margin
            hi = aabbs[k, 1] + gripper.workspace_margin
            ws = np.all((pts > lo) & (pts < hi), axis=1)
        else:
            ws = np.ones(len(pts), bool)
        inner_pts = None if empty_points == "all" else (owner[ws] == k)
        c = count_points_reference(R[sel], t[sel], w[sel], d[sel], h[sel], pts[ws], gripper, inner_pts, chunk)
        col, emp = gripper.decide(c.n_collision, c.n_inner, w=w[sel], d=d[sel], h=h[sel])
        collision[sel] = col
        empty[sel] = emp
        part[sel] = np.where(col, c.part, -1)
    return collision, empty, part


CONTACT_MODELS = ("sdf", "mesh")


def friction(grasps: GraspArray, scene: SceneModel, object_index: np.ndarray, *, todo: np.ndarray,
             contact_at_fingertip: bool = True, contacts: str = "sdf", sdf_config=None) -> np.ndarray:
    """mu_min of the grasps in `todo` (bool) on their assigned object; inf elsewhere.

    contacts="sdf": the evaluator's contact search on the object's signed distance grid (labels.sdf_contacts,
    configured by `sdf_config`); "mesh": rays cast on the mesh, face normals (labels.contacts.cast_jaws).
    """
    mu = np.full(len(grasps), np.inf)
    for sel, jaws in jaw_contacts(grasps, scene, object_index, todo=todo, contact_at_fingertip=contact_at_fingertip,
                                   contacts=contacts, sdf_config=sdf_config):
        mu[sel] = min_friction(jaws)
    return mu


def jaw_contacts(grasps: GraspArray, scene: SceneModel, object_index: np.ndarray, *, todo: np.ndarray,
                 contact_at_fingertip: bool = True, contacts: str = "sdf", sdf_config=None):
    """Yields (grasp indices, their Contacts on the object) per assigned object of the grasps in `todo`."""
    if contacts not in CONTACT_MODELS:
        raise ValueError(f"contacts must be one of {CONTACT_MODELS}, got {contacts!r}")
    if contacts == "sdf":
        from gtg_data.labels.sdf_contacts import SdfContactConfig, sdf_jaws

        sdf_config = sdf_config or SdfContactConfig()
    R, t = grasps.rotations.astype(np.float64), grasps.translations.astype(np.float64)
    off = grasps.depths.astype(np.float64) if contact_at_fingertip else np.zeros(len(grasps))
    centers = t + off[:, None] * R[:, :, 0]
    for k in np.unique(object_index[todo]):
        if k < 0:
            continue
        geom = scene.raycaster(int(k)) if contacts == "mesh" else scene.sdf_field(int(k), sdf_config)
        if geom is None:
            continue
        sel = np.nonzero(todo & (object_index == k))[0]
        T = scene.poses[k]
        if contacts == "sdf" and sdf_config.float32_poses:
            c_obj, axis_obj = _to_object_float32_pose(T, centers[sel], R[sel, :, 1])
        else:
            c_obj = np.einsum("ni,ij->nj", centers[sel] - T[:3, 3], T[:3, :3])  # R_obj^T (c - t_obj)
            axis_obj = np.einsum("ni,ij->nj", R[sel, :, 1], T[:3, :3])
        w = grasps.widths[sel].astype(np.float64)
        yield sel, (cast_jaws(geom, c_obj, axis_obj, w) if contacts == "mesh" else sdf_jaws(geom, c_obj, axis_obj, w))


def _to_object_float32_pose(T: np.ndarray, centers: np.ndarray, axes: np.ndarray):
    """Grasp centres and closing axes into the object frame as the evaluator moves them: its object poses are
    float32 matrices (eval_utils.parse_posevector), the centre goes through their float32 inverse
    (np.linalg.inv of a float32 matrix), the axis through the transposed float32 rotation. The ~1e-8 m this
    differs from the exact transform decides borderline contact searches (SdfContactConfig.float32_poses)."""
    T32 = np.asarray(T).astype(np.float32)
    Tinv = np.linalg.inv(T32).astype(np.float64)
    c_obj = centers @ Tinv[:3, :3].T + Tinv[:3, 3]
    axis_obj = axes @ T32[:3, :3].astype(np.float64)
    return c_obj, axis_obj


def grasp_physics(
    grasps: GraspArray,
    scene: SceneModel,
    gripper: Gripper,
    *,
    assign: str = "nearest",
    empty_points: str = "all",
    contact_at_fingertip: bool = True,
    collision_mode: str = "points",
    friction_for_collided: bool = True,
    chunk: int = 128,
    contacts: str = "sdf",
    sdf_config=None,
) -> Physics:
    """Assignment, collision/empty and exact mu_min for every grasp (contacts are skipped for empty grasps)."""
    if assign == "nearest":
        obj = assign_objects(grasps.translations, scene)
    elif assign == "column":
        obj = _index_from_column(grasps, scene)
    else:
        raise ValueError(f"assign must be 'nearest' or 'column', got {assign!r}")
    if empty_points not in ("all", "object"):
        raise ValueError(f"empty_points must be 'all' or 'object', got {empty_points!r}")
    collision, empty, part = collision_and_empty(grasps, scene, gripper, obj, empty_points=empty_points,
                                                 chunk=chunk)
    if collision_mode == "exact":
        from gtg_data.labels.exact import exact_collision

        collision, part = exact_collision(grasps, scene, gripper)
    elif collision_mode != "points":
        raise ValueError(f"collision_mode must be 'points' or 'exact', got {collision_mode!r}")
    todo = ~empty if friction_for_collided else (~empty & ~collision)
    mu = friction(grasps, scene, obj, todo=todo & (obj >= 0), contact_at_fingertip=contact_at_fingertip,
                  contacts=contacts, sdf_config=sdf_config)
    return Physics(object_index=obj, collision=collision, empty=empty, part=part, mu_min=mu)
