"""A SimWorld of any GraspNet-layout frame: the table and every object from its model mesh at its pose.

The world frame is the frame's table frame (z up, table top at z = 0: the evaluator's table slab), so
gravity is -z. Grasps come in the camera frame of the frame and are moved with T_table<-cam.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from gtg_data.grasp import GraspArray
from gtg_data.sim.bodies import BodySpec, body_from_mesh
from gtg_data.sim.config import SimConfig
from gtg_data.sim.world import SimWorld


def frame_bodies(frame, root, *, config: SimConfig = SimConfig(), cache: dict | None = None) -> list[BodySpec]:
    """BodySpecs of every object of `frame` in its table frame; `cache` (caller's dict) keeps decompositions."""
    cache = {} if cache is None else cache
    bodies = []
    poses = frame.object_poses_table
    for oid in (int(i) for i in np.asarray(frame.object_ids).reshape(-1)):
        key = (oid, config.world.density)
        if key not in cache:
            mesh = root.model(oid).mesh
            cache[key] = body_from_mesh(oid, mesh, np.eye(4), density=config.world.density, decomp=config.decomp)
        proto = cache[key]
        bodies.append(dataclasses.replace(proto, pose=np.asarray(poses[oid], np.float64)))
    return bodies


def world_from_frame(frame, root, *, config: SimConfig = SimConfig(), cache: dict | None = None) -> SimWorld:
    """The simulated scene of a reader Frame (objects from `root`'s models), table frame = world."""
    return SimWorld(frame_bodies(frame, root, config=config, cache=cache), np.eye(4), hand=config.hand, world=config.world)


def grasps_to_world(grasps: GraspArray, frame) -> GraspArray:
    """Camera-frame grasps of `frame` in its table frame (the simulation world)."""
    return grasps.transformed(np.asarray(frame.camera_pose_table, np.float64))
