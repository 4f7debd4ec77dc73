"""Simulated Kinect v1: ray-cast a scene of posed meshes and apply the Kinect depth model (robot.md §1).

Rendering uses Open3D's RaycastingScene (one ray per pixel from the IR camera). Missing data:
range limits, and projector shadows -- a pixel whose surface point cannot be seen from the IR projector
(offset `projector_baseline` along the camera +x axis) gets no reading, as on the real sensor.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import trimesh

from gtg_data.capture.base import Capture, CaptureSource
from gtg_data.capture.kinect import KinectV1Config, apply_kinect_noise
from gtg_data.open3d_import import load_open3d

o3d = load_open3d()

INVALID_ID = o3d.t.geometry.RaycastingScene.INVALID_ID


@dataclass
class RenderResult:
    """Exact (noise-free) render: z depth (H,W) m (0 = miss), hit geometry index (H,W) int (-1 = miss),
    projector-visible mask (H,W) bool, cosine of the incidence angle (H,W)."""

    depth: np.ndarray
    geometry: np.ndarray
    projector_visible: np.ndarray
    cos_incidence: np.ndarray


def camera_rays(config: KinectV1Config) -> np.ndarray:
    """(H,W,3) camera-frame ray directions with z = 1, so a ray parameter t is the depth Z."""
    u, v = np.meshgrid(np.arange(config.width, dtype=np.float64), np.arange(config.height, dtype=np.float64))
    return np.stack([(u - config.cx) / config.fx, (v - config.cy) / config.fy, np.ones_like(u)], axis=2)


def render_depth(meshes: list[trimesh.Trimesh], camera_to_base: np.ndarray, config: KinectV1Config) -> RenderResult:
    """Ray-cast meshes given in the base frame from the camera at camera_to_base (T_base<-camera)."""
    T = np.asarray(camera_to_base, np.float64)
    scene = o3d.t.geometry.RaycastingScene()
    ids = []
    for m in meshes:
        ids.append(scene.add_triangles(
            o3d.core.Tensor(np.asarray(m.vertices, np.float32)),
            o3d.core.Tensor(np.asarray(m.faces, np.uint32))))
    id_to_index = np.full(max(ids, default=0) + 2, -1, np.int64)
    id_to_index[np.asarray(ids, np.int64)] = np.arange(len(ids))
    d_cam = camera_rays(config)
    d_base = d_cam @ T[:3, :3].T
    origin = np.broadcast_to(T[:3, 3], d_base.shape)
    rays = np.concatenate([origin, d_base], axis=2).astype(np.float32)
    ans = scene.cast_rays(o3d.core.Tensor(rays))
    t = ans["t_hit"].numpy().astype(np.float64)
    gid = ans["geometry_ids"].numpy().astype(np.int64)
    hit = np.isfinite(t) & (gid != INVALID_ID)
    geom = np.where(hit, id_to_index[np.where(hit, gid, len(id_to_index) - 1)], -1)
    normals = ans["primitive_normals"].numpy().astype(np.float64)
    unit = d_base / np.linalg.norm(d_base, axis=2, keepdims=True)
    cos_inc = np.abs(np.sum(normals * unit, axis=2))
    # projector shadows: is each hit point visible from the projector?
    proj = T[:3, 3] + T[:3, 0] * config.projector_baseline
    pts = origin + d_base * np.where(hit, t, 0.0)[..., None]
    to_pt = pts - proj
    dist = np.linalg.norm(to_pt, axis=2)
    dirs = to_pt / np.maximum(dist, 1e-12)[..., None]
    prays = np.concatenate([np.broadcast_to(proj, dirs.shape), dirs], axis=2).astype(np.float32)
    tp = scene.cast_rays(o3d.core.Tensor(prays))["t_hit"].numpy().astype(np.float64)
    visible = hit & ~(tp < dist - config.shadow_tolerance)
    depth = np.where(hit, t, 0.0)
    return RenderResult(depth=depth, geometry=geom, projector_visible=visible, cos_incidence=cos_inc)


def shade_rgb(render: RenderResult, colors: np.ndarray) -> np.ndarray:
    """Simple Lambert-like colour image: per-geometry colour (G,3) uint8 times (0.35 + 0.65 cos)."""
    colors = np.asarray(colors, np.float64)
    base = np.zeros((*render.geometry.shape, 3))
    hit = render.geometry >= 0
    base[hit] = colors[render.geometry[hit]]
    shade = 0.35 + 0.65 * np.clip(render.cos_incidence, 0, 1)
    return np.clip(base * shade[..., None], 0, 255).astype(np.uint8)


class SimulatedKinect(CaptureSource):
    """A Kinect v1 looking at a scene of meshes in the robot base frame.

    `set_scene(meshes, colors, labels)` replaces what is in front of the camera (e.g. after an object is
    removed); `capture()` renders it with fresh noise. labels (G,) int: object id per mesh (-1 = table),
    rendered into Capture.label as GraspNet does (0 background, id + 1 for objects)."""

    frame_id = "kinect_depth_optical_frame"

    def __init__(self, camera_to_base: np.ndarray, *, config: KinectV1Config = KinectV1Config(), seed: int = 0,
                 clock=time.time_ns):
        self.config = config
        self.camera_to_base = np.asarray(camera_to_base, np.float64)
        if self.camera_to_base.shape != (4, 4):
            raise ValueError(f"SimulatedKinect camera_to_base must be 4x4, got {self.camera_to_base.shape}")
        self.rng = np.random.default_rng(seed)
        self._clock = clock
        self._meshes: list[trimesh.Trimesh] = []
        self._colors = np.zeros((0, 3), np.uint8)
        self._labels = np.zeros(0, np.int64)
        self._count = 0

    def set_scene(self, meshes, colors=None, labels=None) -> None:
        self._meshes = list(meshes)
        n = len(self._meshes)
        self._colors = np.full((n, 3), 180, np.uint8) if colors is None else np.asarray(colors, np.uint8).reshape(n, 3)
        self._labels = np.full(n, -1, np.int64) if labels is None else np.asarray(labels, np.int64).reshape(n)

    def capture(self) -> Capture:
        if not self._meshes:
            raise ValueError("SimulatedKinect.capture: the scene is empty; call set_scene(meshes) first")
        r = render_depth(self._meshes, self.camera_to_base, self.config)
        depth = apply_kinect_noise(np.where(r.projector_visible, r.depth, 0.0), self.config, self.rng)
        rgb = shade_rgb(r, self._colors)
        label = np.zeros(depth.shape, np.int32)
        hit = r.geometry >= 0
        label[hit] = np.where(self._labels[r.geometry[hit]] >= 0, self._labels[r.geometry[hit]] + 1, 0)
        cap = Capture(depth=depth, rgb=rgb, intrinsics=self.config.intrinsics, timestamp_ns=int(self._clock()),
                      frame_id=self.frame_id, camera_to_base=self.camera_to_base.copy(), index=self._count,
                      label=label)
        self._count += 1
        return cap


def look_at(eye, target, *, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """T_base<-camera of an optical frame at `eye` looking at `target` (+z forward, +y down, +x right)."""
    eye, target, up = (np.asarray(v, np.float64) for v in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        x = np.cross(z, [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, y, z], axis=1)
    T[:3, 3] = eye
    return T
