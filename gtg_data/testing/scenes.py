"""Hand-made labelling scenes and grasps (no reader needed): a box standing on the table, grasps from directions."""

from __future__ import annotations

import numpy as np
import trimesh

from gtg_data.grasp import GraspArray
from gtg_data.labels import SceneModel

BOX_EXTENTS = (0.04, 0.08, 0.10)


def surface_points(mesh: trimesh.Trimesh, count: int = 30000, seed: int = 0) -> np.ndarray:
    """Dense seeded surface samples standing in for a scanned model's vertices."""
    pts, _ = trimesh.sample.sample_surface(mesh, count, seed=seed)
    return np.asarray(pts)


def box_mesh(extents=BOX_EXTENTS) -> trimesh.Trimesh:
    return trimesh.creation.box(extents=extents)


def box_on_table_scene(table: bool = True, extents=BOX_EXTENTS, lift: float = 0.001) -> SceneModel:
    """One box (object id 5) standing on the table; camera frame = table frame (z up, top at z = 0)."""
    mesh = box_mesh(extents)
    pose = np.eye(4)
    pose[2, 3] = extents[2] / 2 + lift
    return SceneModel([5], [pose], [surface_points(mesh)], meshes=[mesh], table_to_camera=np.eye(4) if table else None)


def grasp_rotation(approach, closing) -> np.ndarray:
    """Rotation with columns (approach, closing, approach x closing)."""
    a = np.asarray(approach, float)
    a /= np.linalg.norm(a)
    c = np.asarray(closing, float)
    c -= a * (a @ c)
    c /= np.linalg.norm(c)
    return np.stack([a, c, np.cross(a, c)], axis=1)


def grasps(rows) -> GraspArray:
    """rows: (approach, closing, t, w, d) tuples -> GraspArray (height 0.02, score = row order descending)."""
    R = np.stack([grasp_rotation(a, c) for a, c, _, _, _ in rows])
    t = np.array([r[2] for r in rows], float)
    w = np.array([r[3] for r in rows], float)
    d = np.array([r[4] for r in rows], float)
    scores = np.linspace(1.0, 0.5, len(rows))
    return GraspArray.from_components(R, t, w, depths=d, heights=0.02, scores=scores, object_ids=-1)


def random_rotations(rng: np.random.Generator, n: int) -> np.ndarray:
    """(n, 3, 3) rotation matrices of uniformly random unit quaternions (w, x, y, z) drawn from `rng`."""
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
    ], 1)
