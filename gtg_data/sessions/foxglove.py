"""Builders of the Foxglove protobuf messages a cell session logs (RawImage, CameraCalibration,
PointCloud, FrameTransform, SceneUpdate), from numpy arrays."""

from __future__ import annotations

import numpy as np
from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.PackedElementField_pb2 import PackedElementField
from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from google.protobuf.timestamp_pb2 import Timestamp

from gtg_data.geometry import matrix_to_quat_wxyz
from gtg_data.grasp import GraspArray


def stamp(ns: int) -> Timestamp:
    t = Timestamp()
    t.FromNanoseconds(int(ns))
    return t


def depth_image(depth_m: np.ndarray, ns: int, frame_id: str, *, encoding: str = "32FC1") -> RawImage:
    """Depth as RawImage: "32FC1" float32 metres (exact) or "16UC1" uint16 millimetres (0 = no reading)."""
    h, w = depth_m.shape
    if encoding == "32FC1":
        data, step = np.ascontiguousarray(depth_m, "<f4").tobytes(), 4 * w
    elif encoding == "16UC1":
        mm = np.clip(np.rint(np.asarray(depth_m, np.float64) * 1000.0), 0, 65535).astype("<u2")
        data, step = mm.tobytes(), 2 * w
    else:
        raise ValueError(f"depth encoding must be '32FC1' or '16UC1', got {encoding!r}")
    return RawImage(timestamp=stamp(ns), frame_id=frame_id, width=w, height=h, encoding=encoding, step=step, data=data)


def rgb_image(rgb: np.ndarray, ns: int, frame_id: str) -> RawImage:
    h, w, _ = rgb.shape
    return RawImage(timestamp=stamp(ns), frame_id=frame_id, width=w, height=h, encoding="rgb8", step=3 * w,
                    data=np.ascontiguousarray(rgb, np.uint8).tobytes())


def label_image(label: np.ndarray, ns: int, frame_id: str) -> RawImage:
    h, w = label.shape
    return RawImage(timestamp=stamp(ns), frame_id=frame_id, width=w, height=h, encoding="16UC1", step=2 * w,
                    data=np.clip(label, 0, 65535).astype("<u2").tobytes())


def decode_image(msg) -> np.ndarray:
    """numpy array of a RawImage (32FC1 -> float32 m, 16UC1 -> uint16, rgb8 -> (H,W,3) uint8)."""
    enc = msg.encoding
    if enc == "32FC1":
        return np.frombuffer(msg.data, "<f4").reshape(msg.height, msg.step // 4)[:, : msg.width].astype(np.float32)
    if enc == "16UC1":
        return np.frombuffer(msg.data, "<u2").reshape(msg.height, msg.step // 2)[:, : msg.width].astype(np.uint16)
    if enc == "rgb8":
        return np.frombuffer(msg.data, np.uint8).reshape(msg.height, msg.step)[:, : 3 * msg.width].reshape(
            msg.height, msg.width, 3).copy()
    raise ValueError(f"unsupported RawImage encoding {enc!r}")


def camera_calibration(K: np.ndarray, width: int, height: int, *, ns: int, frame_id: str) -> CameraCalibration:
    """Pinhole calibration without distortion (plumb_bob, D = 0), P = [K | 0]."""
    K = np.asarray(K, np.float64)
    P = np.zeros((3, 4))
    P[:, :3] = K
    return CameraCalibration(timestamp=stamp(ns), frame_id=frame_id, width=width, height=height,
                             distortion_model="plumb_bob", D=[0.0] * 5, K=K.ravel().tolist(),
                             R=np.eye(3).ravel().tolist(), P=P.ravel().tolist())


def point_cloud(points: np.ndarray, ns: int, frame_id: str) -> PointCloud:
    """xyz float32 cloud (point_stride 12) in frame_id."""
    pts = np.ascontiguousarray(points, "<f4").reshape(-1, 3)
    fields = [PackedElementField(name=n, offset=4 * i, type=PackedElementField.FLOAT32) for i, n in enumerate("xyz")]
    pc = PointCloud(timestamp=stamp(ns), frame_id=frame_id, point_stride=12, fields=fields, data=pts.tobytes())
    pc.pose.orientation.w = 1.0
    return pc


def decode_point_cloud(msg) -> np.ndarray:
    offs = {f.name: f.offset for f in msg.fields}
    raw = np.frombuffer(msg.data, np.uint8).reshape(-1, msg.point_stride)
    cols = [raw[:, offs[n]: offs[n] + 4].copy().view("<f4").reshape(-1) for n in "xyz"]
    return np.stack(cols, axis=1).astype(np.float32)


def frame_transform(T_parent_child: np.ndarray, ns: int, *, parent: str, child: str) -> FrameTransform:
    T = np.asarray(T_parent_child, np.float64)
    q = matrix_to_quat_wxyz(T[:3, :3])
    ft = FrameTransform(timestamp=stamp(ns), parent_frame_id=parent, child_frame_id=child)
    ft.translation.x, ft.translation.y, ft.translation.z = (float(v) for v in T[:3, 3])
    ft.rotation.w, ft.rotation.x, ft.rotation.y, ft.rotation.z = (float(v) for v in q)
    return ft


def transform_matrix(ft) -> np.ndarray:
    from gtg_data.geometry import quat_wxyz_to_matrix

    T = np.eye(4)
    T[:3, :3] = quat_wxyz_to_matrix([ft.rotation.w, ft.rotation.x, ft.rotation.y, ft.rotation.z])
    T[:3, 3] = [ft.translation.x, ft.translation.y, ft.translation.z]
    return T


def _gripper_cubes(R: np.ndarray, t: np.ndarray, width: float, depth: float, height: float,
                   finger_width: float, finger_length: float):
    """(pose matrix, size) of left finger, right finger and palm in GraspNet's gripper frame (x approach)."""
    boxes = []
    fx = depth - finger_length / 2  # fingers from x = depth - finger_length to x = depth
    for side in (-1, 1):
        boxes.append(((fx, side * (width / 2 + finger_width / 2), 0.0), (finger_length, finger_width, height)))
    palm_x = depth - finger_length - finger_width / 2
    boxes.append(((palm_x, 0.0, 0.0), (finger_width, width + 2 * finger_width, height)))
    out = []
    for centre, size in boxes:
        c = R @ np.asarray(centre) + t
        out.append((c, size))
    return out


def grasp_scene_update(grasps: GraspArray, ns: int, frame_id: str, *, entity_prefix: str, color=(0.1, 0.8, 0.2, 0.9),
                       finger_width: float = 0.01, finger_length: float = 0.06, lifetime_s: float = 0.0) -> SceneUpdate:
    """One SceneEntity per grasp with three cubes (two fingers and the palm) so Foxglove draws it in 3-D."""
    upd = SceneUpdate()
    R_all = grasps.rotations.astype(np.float64)
    for i in range(len(grasps)):  # markers for display only (a few dozen), not a hot path
        ent = upd.entities.add()
        ent.timestamp.CopyFrom(stamp(ns))
        ent.frame_id = frame_id
        ent.id = f"{entity_prefix}{i}"
        if lifetime_s > 0:
            ent.lifetime.FromNanoseconds(int(lifetime_s * 1e9))
        q = matrix_to_quat_wxyz(R_all[i])
        for c, size in _gripper_cubes(R_all[i], grasps.translations[i].astype(np.float64), float(grasps.widths[i]),
                                      float(grasps.depths[i]), float(grasps.heights[i]), finger_width, finger_length):
            cube = ent.cubes.add()
            cube.pose.position.x, cube.pose.position.y, cube.pose.position.z = (float(v) for v in c)
            cube.pose.orientation.w, cube.pose.orientation.x, cube.pose.orientation.y, cube.pose.orientation.z = (
                float(v) for v in q)
            cube.size.x, cube.size.y, cube.size.z = (float(v) for v in size)
            cube.color.r, cube.color.g, cube.color.b, cube.color.a = color
        md = ent.metadata.add()
        md.key, md.value = "score", f"{float(grasps.scores[i]):.4f}"
    return upd


__all__ = [
    "CameraCalibration", "FrameTransform", "PointCloud", "RawImage", "SceneEntity", "SceneUpdate", "stamp",
    "depth_image", "rgb_image", "label_image", "decode_image", "camera_calibration", "point_cloud",
    "decode_point_cloud", "frame_transform", "transform_matrix", "grasp_scene_update",
]
