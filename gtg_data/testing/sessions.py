"""A small seeded MCAP cell session written through SessionWriter (every schema), for tests and benchmarks."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gtg_data.capture import Capture
from gtg_data.grasp import GraspArray
from gtg_data.robot import DeltaGeometry, SimulatedDeltaDriver
from gtg_data.sessions import SessionWriter


def random_capture(i: int, rng) -> Capture:
    """A small seeded RGB-D capture (24 x 32, some holes, labels), the i-th of a session."""
    depth = rng.uniform(0.6, 0.9, (24, 32)).astype(np.float32)
    depth[0, :5] = 0
    rgb = rng.integers(0, 255, (24, 32, 3), dtype=np.uint8)
    T = np.eye(4)
    T[:3, :3] = [[1, 0, 0], [0, -1, 0], [0, 0, -1]]
    T[:3, 3] = [0.01 * i, 0.0, 0.1]
    K = np.array([[30.0, 0, 15.5], [0, 30.0, 11.5], [0, 0, 1]])
    return Capture(depth=depth, rgb=rgb, intrinsics=K, timestamp_ns=1_000_000_000 + i * 50_000_000, frame_id="kinect_depth_optical_frame", camera_to_base=T, index=i,
                   label=(depth > 0.8).astype(np.int32) * 3)


def topdown_grasps(n: int, rng) -> GraspArray:
    """n seeded top-down grasps (approach -z, random yaw, width 0.1)."""
    yaw = rng.uniform(0, np.pi, n)
    x = np.tile([0.0, 0.0, -1.0], (n, 1))
    y = np.stack([np.cos(yaw), np.sin(yaw), np.zeros(n)], 1)
    R = np.stack([x, y, np.cross(x, y)], axis=2)
    return GraspArray.from_components(R, rng.uniform(-0.1, 0.1, (n, 3)), 0.1)


def write_session(path: Path, attempts: int = 4, flush_each: bool = True, *, scenes: int = 1) -> dict:
    """A seeded session of `attempts` attempts through every SessionWriter log call, split in order over
    `scenes` scenes (1..scenes); returns its counts per topic."""
    rng = np.random.default_rng(0)
    driver = SimulatedDeltaDriver(geometry=DeltaGeometry().scaled(2.0), clock=iter(range(2_000_000_000, 3_000_000_000, 1000)).__next__)
    expected = {}
    with SessionWriter(path, chunk_size=4096) as w:
        w.metadata("gtg.session", {"software": "test", "seed": 0, "config": {"a": 1}})
        for i in range(attempts):
            cap = random_capture(i, rng)
            w.log_capture(cap)
            g = topdown_grasps(30, rng)
            scores = rng.uniform(-1, 1, 30).astype(np.float32)
            ns = cap.timestamp_ns + 1000
            w.log_cloud(rng.normal(size=(100, 3)).astype(np.float32), ns)
            scene = 1 + i * scenes // attempts
            w.log_candidates(g, scores, np.ones(30, bool), ns=ns, scene=scene, attempt=i + 1, capture_index=i,
                             scorer="test", chosen_index=int(np.argmax(scores)), markers=5)
            st = driver.move_joints(np.deg2rad([30.0, 40.0, 50.0]))
            w.log_joint_command(ns + 1, attempt=i + 1, waypoint="above", theta=st.theta, yaw=0.1, xyz=st.xyz)
            w.log_joint_state(st, i + 1)
            w.log_gripper(driver.close_gripper(), i + 1)
            w.log_outcome(ns + 5, {"scene": scene, "attempt": i + 1, "success": bool(i % 2), "reason": "x",
                                   "objects_remaining": 3})
            if flush_each:
                w.flush()
        expected = dict(w.counts)
    return expected
