"""Foxglove messages of the inspection views: RGB point clouds and SceneUpdates with one entity per grasp
(the gripper's boxes), per grasp graph (nodes + kNN edges) and per object model (triangle list).

Builds on gtg_data.sessions.foxglove (timestamps, transforms, plain clouds); these add what a dataset
view needs. Filling protobuf messages loops per entity; the geometry is computed batched beforehand.
"""

from __future__ import annotations

import numpy as np
from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
from foxglove_schemas_protobuf.PackedElementField_pb2 import PackedElementField
from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud
from foxglove_schemas_protobuf.SceneEntityDeletion_pb2 import SceneEntityDeletion
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

from gtg_data.geometry import matrix_to_quat_wxyz
from gtg_data.sessions.foxglove import stamp
from gtg_data.views import colors as cm
from gtg_data.views.boxes import gripper_boxes, to_camera


def rgb_point_cloud(points: np.ndarray, rgb: np.ndarray | None, *, ns: int, frame_id: str) -> PointCloud:
    """xyz float32 + red/green/blue/alpha uint8 fields (stride 16); rgb (N, 3) uint8 or None (grey)."""
    pts = np.ascontiguousarray(points, "<f4").reshape(-1, 3)
    n = len(pts)
    rec = np.zeros(n, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("red", "u1"), ("green", "u1"),
                             ("blue", "u1"), ("alpha", "u1")])
    rec["x"], rec["y"], rec["z"] = pts[:, 0], pts[:, 1], pts[:, 2]
    col = (np.asarray(cm.CLOUD_COLOR[:3]) * 255).astype(np.uint8) if rgb is None else np.asarray(rgb, np.uint8)
    col = np.broadcast_to(col, (n, 3))
    rec["red"], rec["green"], rec["blue"], rec["alpha"] = col[:, 0], col[:, 1], col[:, 2], 255
    fields = [PackedElementField(name=c, offset=4 * i, type=PackedElementField.FLOAT32) for i, c in enumerate("xyz")]
    fields += [PackedElementField(name=c, offset=12 + i, type=PackedElementField.UINT8)
               for i, c in enumerate(("red", "green", "blue", "alpha"))]
    pc = PointCloud(timestamp=stamp(ns), frame_id=frame_id, point_stride=16, fields=fields, data=rec.tobytes())
    pc.pose.orientation.w = 1.0
    return pc


def _set_pose(pose, position, quat_wxyz) -> None:
    pose.position.x, pose.position.y, pose.position.z = (float(v) for v in position)
    pose.orientation.w, pose.orientation.x, pose.orientation.y, pose.orientation.z = (float(v) for v in quat_wxyz)


def _set_color(color, rgba) -> None:
    color.r, color.g, color.b, color.a = (float(v) for v in rgba)


def _new_entity(upd: SceneUpdate, ns: int, frame_id: str, entity_id: str, metadata: dict | None):
    ent = upd.entities.add()
    ent.timestamp.CopyFrom(stamp(ns))
    ent.frame_id = frame_id
    ent.id = entity_id
    for k, v in (metadata or {}).items():
        md = ent.metadata.add()
        md.key, md.value = str(k), str(v)
    return ent


def delete_all(upd: SceneUpdate, ns: int) -> None:
    """Clear the entities of earlier updates on this topic (a new unit replaces the previous one)."""
    d = upd.deletions.add()
    d.timestamp.CopyFrom(stamp(ns))
    d.type = SceneEntityDeletion.ALL


def add_grasp_entities(upd: SceneUpdate, grasps, *, gripper, rgba: np.ndarray, ids, metadata, ns: int,
                       frame_id: str, highlight_part=None, max_width: float | None = None) -> None:
    """One entity per grasp: a cube per gripper box (gripper TOML), posed in frame_id (camera frame).

    rgba (N, 4) colour per grasp; highlight_part (N,) box index drawn in cm.HIGHLIGHT_COLOR (-1 none).
    """
    centres, sizes = gripper_boxes(grasps, gripper, max_width=max_width)
    world = to_camera(grasps, centres)
    R = grasps.rotations.astype(np.float64)
    hl = np.full(len(grasps), -1) if highlight_part is None else np.asarray(highlight_part).reshape(-1)
    for i in range(len(grasps)):  # display entities, tens to a few thousand
        ent = _new_entity(upd, ns, frame_id, ids[i], metadata[i])
        q = matrix_to_quat_wxyz(R[i])
        for b in range(centres.shape[1]):
            cube = ent.cubes.add()
            _set_pose(cube.pose, world[i, b], q)
            cube.size.x, cube.size.y, cube.size.z = (float(v) for v in sizes[i, b])
            _set_color(cube.color, cm.HIGHLIGHT_COLOR if b == hl[i] else rgba[i])


def add_graph_entities(upd: SceneUpdate, csr, *, ids, frame_ids, metadata, ns: int, node_size: float = 0.002,
                       edges: bool = True) -> None:
    """One entity per graph: its nodes as spheres (inside blue, outside grey) in the grasp's own frame
    (frame_ids[i], gripper frame, published on /tf) plus its kNN edges as one line list."""
    ptr = np.asarray(csr.node_ptr)
    for i in range(len(ptr) - 1):
        a, b = int(ptr[i]), int(ptr[i + 1])
        ent = _new_entity(upd, ns, frame_ids[i], ids[i], metadata[i])
        xyz = np.asarray(csr.node_xyz[a:b], np.float64)
        region = np.asarray(csr.node_region[a:b])
        for p, r in zip(xyz, region):
            s = ent.spheres.add()
            _set_pose(s.pose, p, (1.0, 0.0, 0.0, 0.0))
            s.size.x = s.size.y = s.size.z = node_size
            _set_color(s.color, cm.NODE_COLORS.get(int(r), cm.UNKNOWN_COLOR))
        if edges and b > a:
            nbr = np.asarray(csr.nbr[a:b], np.int64)
            src = np.repeat(np.arange(b - a), nbr.shape[1])
            dst = nbr.reshape(-1)
            keep = (dst < b - a) & (dst != src)
            line = ent.lines.add()
            line.type = LinePrimitive.LINE_LIST
            line.thickness = 1.0
            line.scale_invariant = True
            line.pose.orientation.w = 1.0
            _set_color(line.color, cm.EDGE_COLOR)
            for j in np.stack([src[keep], dst[keep]], axis=1).reshape(-1):
                pt = line.points.add()
                pt.x, pt.y, pt.z = (float(v) for v in xyz[j])


def add_model_entity(upd: SceneUpdate, object_id: int, *, vertices: np.ndarray, faces: np.ndarray, ns: int,
                     frame_id: str, metadata: dict | None = None) -> None:
    """An object model as one TriangleListPrimitive (indexed) in its own frame (object pose on /tf)."""
    ent = _new_entity(upd, ns, frame_id, f"object_{int(object_id)}", metadata)
    tri = ent.triangles.add()
    tri.pose.orientation.w = 1.0
    _set_color(tri.color, cm.object_color(object_id))
    v = np.asarray(vertices, np.float64)
    for p in v:
        pt = tri.points.add()
        pt.x, pt.y, pt.z = float(p[0]), float(p[1]), float(p[2])
    tri.indices.extend(np.asarray(faces, np.int64).reshape(-1).tolist())


def pose_quat(T: np.ndarray):
    T = np.asarray(T, np.float64)
    return T[:3, 3], matrix_to_quat_wxyz(T[:3, :3])
