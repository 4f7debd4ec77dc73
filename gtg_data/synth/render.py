"""Ray-cast rendering of a table scene (open3d RaycastingScene, one cast_rays per image) and the sensor model."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import trimesh

from gtg_data.graspnet.constants import IMAGE_SIZE
from gtg_data.open3d_import import load_open3d
from gtg_data.synth.config import SensorConfig, SynthConfig

o3d = load_open3d()

TABLE_RGB = np.array([0.70, 0.58, 0.44])  # light wood
BACKGROUND_RGB = np.array([0.12, 0.12, 0.14])  # what lies beyond the table
AMBIENT = 0.35  # share of colour that does not depend on the surface angle


@dataclass(frozen=True, kw_only=True)
class RenderResult:
    depth: np.ndarray  # (H,W) float64 metres, 0 = no hit
    label: np.ndarray  # (H,W) int32, object id + 1, 0 table/background
    rgb: np.ndarray  # (H,W,3) uint8
    cos_incidence: np.ndarray  # (H,W) |cos| between ray and surface normal, 0 no hit


def object_color(obj_id: int) -> np.ndarray:
    """A stable saturated colour per object id (golden-ratio hues)."""
    h = (obj_id * 0.618033988749895) % 1.0
    hsv = np.uint8([[[int(h * 179), 200, 220]]])
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)[0, 0].astype(np.float64) / 255.0


class SceneRenderer:
    """Table slab plus posed objects in the table frame; renders any pinhole camera pose."""

    def __init__(self, meshes: dict[int, trimesh.Trimesh], poses: dict[int, np.ndarray], config: SynthConfig):
        self.scene = o3d.t.geometry.RaycastingScene()
        sx, sy = config.table_size
        table = trimesh.creation.box((sx, sy, config.table_thickness))
        table.apply_translation([0, 0, -config.table_thickness / 2])
        geom_label = [0]
        geom_color = [TABLE_RGB]
        self.scene.add_triangles(self._o3d(table.vertices, table.faces))
        for oid, mesh in meshes.items():
            v = trimesh.transform_points(mesh.vertices, poses[oid])
            self.scene.add_triangles(self._o3d(v, mesh.faces))
            geom_label.append(oid + 1)
            geom_color.append(object_color(oid))
        self.geom_label = np.asarray(geom_label + [0], np.int32)  # last entry: no hit
        self.geom_color = np.vstack(geom_color + [BACKGROUND_RGB]).astype(np.float32)
        self._ray_cache: dict = {}

    @staticmethod
    def _o3d(v, f):
        m = o3d.t.geometry.TriangleMesh()
        m.vertex.positions = o3d.core.Tensor(np.asarray(v, np.float32))
        m.triangle.indices = o3d.core.Tensor(np.asarray(f, np.int32))
        return m

    def _pixel_rays(self, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Camera-frame ray directions (z = 1) through every pixel (u, v), and their lengths (cached per K)."""
        key = tuple(np.round(np.asarray(K, np.float64).ravel(), 9))
        if key not in self._ray_cache:
            W, H = IMAGE_SIZE
            u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
            d = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], axis=-1).reshape(-1, 3)
            self._ray_cache[key] = (d.astype(np.float32), np.linalg.norm(d, axis=1).astype(np.float32))
        return self._ray_cache[key]

    def render(self, T_table_cam: np.ndarray, K: np.ndarray) -> RenderResult:
        """Exact depth (z along the optical axis), labels and Lambert-shaded colour for one view.

        Rays go through the pixel coordinates (u, v) used by the back-projection (§a.2), so a rendered
        depth back-projects exactly onto the surface."""
        W, H = IMAGE_SIZE
        d_cam, d_len = self._pixel_rays(K)
        rays = np.empty((len(d_cam), 6), np.float32)
        rays[:, :3] = T_table_cam[:3, 3]
        R = T_table_cam[:3, :3].astype(np.float32)
        for k in range(3):  # per-axis multiply-add: avoids BLAS thread start-up on a (N,3)x(3,3) product
            rays[:, 3 + k] = d_cam[:, 0] * R[k, 0] + d_cam[:, 1] * R[k, 1] + d_cam[:, 2] * R[k, 2]
        hit = self.scene.cast_rays(o3d.core.Tensor(rays))
        t_hit = hit["t_hit"].numpy()  # in units of the direction, whose camera z is 1: t_hit = depth
        ok = np.isfinite(t_hit)
        gid = np.where(ok, hit["geometry_ids"].numpy(), len(self.geom_label) - 1).astype(np.int64)
        normals = hit["primitive_normals"].numpy()
        cos = np.abs(np.einsum("ij,ij->i", rays[:, 3:], normals)) / d_len
        cos[~ok] = 0.0
        shade = np.where(ok, AMBIENT + (1 - AMBIENT) * cos, 1.0).astype(np.float32)
        rgb = self.geom_color[gid] * (255.0 * shade)[:, None] + 0.5
        return RenderResult(
            depth=np.where(ok, t_hit, 0.0).astype(np.float64).reshape(H, W),
            label=self.geom_label[gid].reshape(H, W),
            rgb=np.clip(rgb, 0, 255).astype(np.uint8).reshape(H, W, 3),
            cos_incidence=cos.reshape(H, W),
        )


def apply_sensor(res: RenderResult, sensor: SensorConfig, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(depth metres, rgb) after the sensor model: sigma = a z^2 noise, dropped depth at discontinuities,
    at grazing angles and in random holes. The label image stays exact (GraspNet renders it from models)."""
    depth, rgb = res.depth.copy(), res.rgb
    if not sensor.noise:
        return depth, rgb
    valid = depth > 0
    jump = np.zeros(depth.shape, bool)
    dz_x = np.abs(np.diff(depth, axis=1)) > sensor.edge_jump
    dz_y = np.abs(np.diff(depth, axis=0)) > sensor.edge_jump
    jump[:, 1:] |= dz_x
    jump[:, :-1] |= dz_x
    jump[1:] |= dz_y
    jump[:-1] |= dz_y
    if sensor.edge_dilation_px > 0:
        k = 2 * sensor.edge_dilation_px + 1
        jump = cv2.dilate(jump.astype(np.uint8), np.ones((k, k), np.uint8)) > 0
    grazing = res.cos_incidence < np.cos(np.deg2rad(sensor.grazing_angle_deg))
    holes = np.zeros(depth.shape, np.uint8)
    H, W = depth.shape
    n_holes = rng.poisson(sensor.hole_rate)
    centres = np.stack([rng.integers(0, W, n_holes), rng.integers(0, H, n_holes)], axis=1)
    radii = rng.integers(sensor.hole_radius_px[0], sensor.hole_radius_px[1] + 1, n_holes)
    for (cx, cy), r in zip(centres, radii):  # a handful of holes per image, not per pixel
        cv2.circle(holes, (int(cx), int(cy)), int(r), 1, -1)
    noisy = depth + rng.standard_normal(depth.shape, dtype=np.float32) * (sensor.depth_sigma_coeff * depth**2)
    drop = ~valid | jump | grazing | (holes > 0) | (noisy <= 0)
    noisy[drop] = 0.0
    if sensor.rgb_noise_std > 0:
        rgb = np.clip(rgb + rng.standard_normal(rgb.shape, dtype=np.float32) * np.float32(sensor.rgb_noise_std) + 0.5,
                      0, 255).astype(np.uint8)
    return noisy, rgb
