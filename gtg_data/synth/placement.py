"""Clutter: objects resting on the table (z = 0) in stable poses, without interpenetration (python-fcl)."""

from __future__ import annotations

import logging
from dataclasses import dataclass

import fcl
import numpy as np
import trimesh

from gtg_data.geometry import make_transform, rotation_about_axis
from gtg_data.synth.config import SynthConfig

log = logging.getLogger(__name__)


@dataclass(frozen=True, kw_only=True)
class PlacedObject:
    obj_id: int
    pose: np.ndarray  # (4,4) T_table<-obj


class CollisionModel:
    """fcl BVH of a mesh plus its stable resting poses (computed once per model)."""

    def __init__(self, mesh: trimesh.Trimesh):
        self.mesh = mesh
        self.bvh = fcl.BVHModel()
        self.bvh.beginModel(len(mesh.vertices), len(mesh.faces))
        self.bvh.addSubModel(np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int32))
        self.bvh.endModel()
        self.rest_poses, self.rest_probs = stable_poses(mesh)

    def resting_pose(self, rng: np.random.Generator, xy, yaw: float) -> np.ndarray:
        """T_table<-obj: a stable pose (by its probability), turned by yaw, lowest point on z = 0, centre at xy."""
        T = self.rest_poses[rng.choice(len(self.rest_poses), p=self.rest_probs)]
        T = make_transform(rotation_about_axis([0, 0, 1], yaw), [0, 0, 0]) @ T
        v = trimesh.transform_points(self.mesh.vertices, T)
        lo, hi = v.min(axis=0), v.max(axis=0)
        T[:3, 3] += np.array([xy[0] - 0.5 * (lo[0] + hi[0]), xy[1] - 0.5 * (lo[1] + hi[1]), -lo[2]])
        return T

    def fcl_object(self, T: np.ndarray) -> fcl.CollisionObject:
        return fcl.CollisionObject(self.bvh, fcl.Transform(T[:3, :3], T[:3, 3]))


def stable_poses(mesh: trimesh.Trimesh) -> tuple[np.ndarray, np.ndarray]:
    """Resting poses by the stable-face rule: a (coplanar) facet of the convex hull is stable when the centre
    of mass projects into it along its normal. Each stable facet's probability is proportional to the solid
    angle it subtends from the centre of mass (a quasi-static drop). Returns (poses (P,4,4) rotating the facet
    normal to -z, probabilities (P,)). Vectorised over hull triangles; replaces trimesh's compute_stable_poses,
    which is ~1 s per dense model."""
    hull = mesh.convex_hull
    com = np.asarray(mesh.center_mass, np.float64)
    tri = hull.triangles - com  # (F,3,3) relative to the COM
    n = hull.face_normals
    # projection of the COM (origin) onto each face plane, then barycentric inside test
    p = n * np.einsum("ij,ij->i", tri[:, 0], n)[:, None]
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    inside = np.ones(len(tri), bool)
    for u, v in ((a, b), (b, c), (c, a)):
        inside &= np.einsum("ij,ij->i", np.cross(v - u, p - u), n) >= -1e-12
    # solid angle of each triangle seen from the COM (Van Oosterom & Strackee)
    la, lb, lc = (np.linalg.norm(x, axis=1) for x in (a, b, c))
    num = np.abs(np.einsum("ij,ij->i", a, np.cross(b, c)))
    den = la * lb * lc + np.einsum("ij,ij->i", a, b) * lc + np.einsum("ij,ij->i", a, c) * lb + np.einsum("ij,ij->i", b, c) * la
    omega = 2 * np.arctan2(num, den)
    group = np.arange(len(tri))
    for k, f in enumerate(hull.facets):  # coplanar faces form one resting facet
        group[f] = len(tri) + k
    _, gid = np.unique(group, return_inverse=True)
    g_stable = np.bincount(gid, weights=inside.astype(float)) > 0
    g_omega = np.bincount(gid, weights=omega)
    g_normal = np.zeros((gid.max() + 1, 3))
    np.add.at(g_normal, gid, n * hull.area_faces[:, None])
    keep = np.nonzero(g_stable & (g_omega > 0))[0]
    if len(keep) == 0:  # numerical corner case: rest on the largest-solid-angle facet
        keep = np.array([int(np.argmax(g_omega))])
    normals = g_normal[keep] / np.linalg.norm(g_normal[keep], axis=1, keepdims=True)
    prob = g_omega[keep] / g_omega[keep].sum()
    return rotations_to_down(normals), prob


def rotations_to_down(normals: np.ndarray) -> np.ndarray:
    """(P,4,4) rotations taking each unit normal to -z (Rodrigues, vectorised; 180 deg about x for +z)."""
    n = np.asarray(normals, np.float64)
    v = np.stack([-n[:, 1], n[:, 0], np.zeros(len(n))], axis=1)  # n x (0, 0, -1)
    c = -n[:, 2]
    V = np.zeros((len(n), 3, 3))
    V[:, 0, 1], V[:, 0, 2], V[:, 1, 0] = -v[:, 2], v[:, 1], v[:, 2]
    V[:, 1, 2], V[:, 2, 0], V[:, 2, 1] = -v[:, 0], -v[:, 1], v[:, 0]
    flip = c < -1 + 1e-9
    scale = np.where(flip, 0.0, 1.0 / np.where(flip, 1.0, 1.0 + c))
    T = np.tile(np.eye(4), (len(n), 1, 1))
    T[:, :3, :3] = np.eye(3) + V + (V @ V) * scale[:, None, None]
    T[flip, :3, :3] = np.diag([1.0, -1.0, -1.0])
    return T


def _collides(obj: fcl.CollisionObject, others: list[fcl.CollisionObject]) -> bool:
    req = fcl.CollisionRequest()
    for o in others:
        if fcl.collide(obj, o, req, fcl.CollisionResult()):
            return True
    return False


def place_objects(models: dict[int, CollisionModel], obj_ids: list[int], *, rng: np.random.Generator,
                  config: SynthConfig) -> list[PlacedObject]:
    """Place each object at a random stable, non-penetrating pose in the placement disc (widened up to 1.5x
    over the tries when crowded); a share
    (touch_fraction) is then slid towards the placed objects' centre until the next step would collide,
    so those rest within slide_step of a neighbour. An object that finds no free spot is left out."""
    placed: list[PlacedObject] = []
    fcl_objs: list[fcl.CollisionObject] = []
    for oid in obj_ids:
        cm = models[oid]
        pose = None
        for k in range(config.max_placement_tries):
            grow = 1.0 + 0.5 * k / config.max_placement_tries  # widen the disc up to 1.5x when crowded
            r = grow * config.placement_radius * np.sqrt(rng.uniform())
            a = rng.uniform(0, 2 * np.pi)
            T = cm.resting_pose(rng, (r * np.cos(a), r * np.sin(a)), rng.uniform(0, 2 * np.pi))
            if not _collides(cm.fcl_object(T), fcl_objs):
                pose = T
                break
        if pose is None:
            log.warning("object %d: no free placement after %d tries; left out", oid, config.max_placement_tries)
            continue
        if placed and rng.uniform() < config.touch_fraction:
            pose = _slide_to_contact(cm, pose, fcl_objs, placed, config)
        placed.append(PlacedObject(obj_id=oid, pose=pose))
        fcl_objs.append(cm.fcl_object(pose))
    return placed


def _slide_to_contact(cm, pose, fcl_objs, placed, config) -> np.ndarray:
    target = np.mean([p.pose[:2, 3] for p in placed], axis=0)
    d = target - pose[:2, 3]
    dist = float(np.linalg.norm(d))
    if dist < 1e-6:
        return pose
    step = d / dist * config.slide_step
    for _ in range(int(dist / config.slide_step)):
        T = pose.copy()
        T[:2, 3] += step
        if _collides(cm.fcl_object(T), fcl_objs):
            break
        pose = T
    return pose
