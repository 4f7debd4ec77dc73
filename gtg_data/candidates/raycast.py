"""Depth images of trimesh scenes by ray casting (Open3D), for synthetic tests and benchmarks.

A pinhole camera sits at the origin of the mesh frame looking along +z (x right, y down), as the
GraspNet camera frame. Pixels whose ray misses every mesh get depth 0 (no reading).
"""

from __future__ import annotations

import numpy as np

from gtg_data.open3d_import import load_open3d


def render_depth(meshes, K: np.ndarray, height: int, width: int, return_ids: bool = False,
                 return_normals: bool = False):
    """Metric z-depth (H,W) float32 of `meshes` (trimesh.Trimesh list) seen from the origin.

    With `return_ids`, also an (H,W) int32 image of the index of the mesh hit (-1 for none); with
    `return_normals`, also the (H,W,3) exact face normals, oriented towards the camera.
    """
    o3d = load_open3d()

    K = np.asarray(K, np.float64)
    if height < 1 or width < 1:
        raise ValueError(f"image size must be positive, got {height}x{width}")
    scene = o3d.t.geometry.RaycastingScene()
    for m in meshes:
        scene.add_triangles(o3d.core.Tensor(np.asarray(m.vertices, np.float32)),
                            o3d.core.Tensor(np.asarray(m.faces, np.uint32)))
    v, u = np.mgrid[0:height, 0:width]
    dirs = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u, float)], axis=-1)
    rays = np.concatenate([np.zeros_like(dirs), dirs], axis=-1).reshape(-1, 6).astype(np.float32)
    ans = scene.cast_rays(o3d.core.Tensor(rays))
    t_hit = ans["t_hit"].numpy().reshape(height, width)
    depth = np.where(np.isfinite(t_hit), t_hit, 0.0).astype(np.float32)  # dir has z = 1, so t = z
    out = [depth]
    if return_ids:
        ids = ans["geometry_ids"].numpy().reshape(height, width).astype(np.int64)
        out.append(np.where(np.isfinite(t_hit), ids, -1).astype(np.int32))
    if return_normals:
        nrm = ans["primitive_normals"].numpy().reshape(height, width, 3).astype(np.float64)
        flip = np.einsum("hwc,hwc->hw", nrm, dirs) > 0
        nrm[flip] *= -1.0
        out.append(np.where(np.isfinite(t_hit)[..., None], nrm, 0.0))
    return out[0] if len(out) == 1 else tuple(out)
