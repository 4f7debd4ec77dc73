"""Exact collision mode: python-fcl boxes of the gripper vs the posed object meshes and the table slab.

For users who want mesh precision instead of the evaluator's 0.008-voxel point test. Broad phase with
two DynamicAABBTree managers (all gripper boxes vs the scene), narrow phase in fcl. The empty check stays
point-based (it is a point count by definition).
"""

from __future__ import annotations

import fcl
import numpy as np

from gtg_data.grasp import GraspArray
from gtg_data.labels.gripper import Gripper
from gtg_data.labels.scene import SceneModel


def _scene_objects(scene: SceneModel) -> list:
    objs = []
    for T, mesh in zip(scene.poses, scene.meshes):
        if mesh is None:
            continue
        bvh = fcl.BVHModel()
        bvh.beginModel(len(mesh.vertices), len(mesh.faces))
        bvh.addSubModel(np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64))
        bvh.endModel()
        objs.append(fcl.CollisionObject(bvh, fcl.Transform(T[:3, :3], T[:3, 3])))
    if scene.table_to_camera is not None:
        tc = scene.table_config
        box = fcl.Box(2 * tc.half_size, 2 * tc.half_size, tc.thickness)
        T = scene.table_to_camera
        centre = T[:3, :3] @ np.array([0.0, 0.0, -0.5 * tc.thickness]) + T[:3, 3]
        objs.append(fcl.CollisionObject(box, fcl.Transform(T[:3, :3], centre)))
    return objs


def exact_collision(grasps: GraspArray, scene: SceneModel, gripper: Gripper,
                    max_contacts: int = 10_000_000) -> tuple[np.ndarray, np.ndarray]:
    """(collision (N,) bool, part (N,) int8 first colliding box) by fcl on meshes and the table box."""
    n, nb = len(grasps), len(gripper.boxes)
    collision = np.zeros(n, bool)
    part = np.full(n, -1, np.int8)
    scene_objs = _scene_objects(scene)
    if n == 0 or not scene_objs:
        return collision, part
    b = gripper.all_bounds(grasps.widths, grasps.depths, grasps.heights)[:, :nb]  # (N, B, 6)
    size = b[..., 1::2] - b[..., 0::2]
    mid = 0.5 * (b[..., 1::2] + b[..., 0::2])
    R = grasps.rotations.astype(np.float64)
    centre = np.einsum("nij,nbj->nbi", R, mid) + grasps.translations.astype(np.float64)[:, None, :]
    grip_objs, owner = [], {}
    for g in range(n):  # building fcl objects is per box by nature of the fcl API
        for bi in range(nb):
            if np.any(size[g, bi] <= 0):
                continue
            geom = fcl.Box(*size[g, bi])
            owner[id(geom)] = (g, bi)
            grip_objs.append((geom, fcl.CollisionObject(geom, fcl.Transform(R[g], centre[g, bi]))))
    m1 = fcl.DynamicAABBTreeCollisionManager()
    m1.registerObjects([o for _, o in grip_objs])
    m1.setup()
    m2 = fcl.DynamicAABBTreeCollisionManager()
    m2.registerObjects(scene_objs)
    m2.setup()
    # python-fcl hands the registered geometry objects back in the contacts, so id() maps them to boxes
    request = fcl.CollisionRequest(num_max_contacts=max_contacts, enable_contact=True)
    data = fcl.CollisionData(request=request)
    m1.collide(m2, data, fcl.defaultCollisionCallback)
    hits = []
    for c in data.result.contacts:
        key = owner.get(id(c.o1)) or owner.get(id(c.o2))
        if key is not None:
            hits.append(key)
    if hits:
        h = np.array(hits)
        collision[h[:, 0]] = True
        first = np.full(n, nb, np.int64)
        np.minimum.at(first, h[:, 0], h[:, 1])
        part = np.where(first < nb, first, -1).astype(np.int8)
    return collision, part
