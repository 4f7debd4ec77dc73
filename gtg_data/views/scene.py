"""What the views draw around the grasps: the frame's RGB cloud, its object models (decimated), the /tf
tree, and writing one scene (cloud + objects + grasps + graphs) into an MCAP through SessionWriter."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

from gtg_data.open3d_import import load_open3d
from gtg_data.sessions import foxglove as fx

# topics and frames of the inspection MCAPs (docs/inspection.md)
POINTS = "/scene/points"  # foxglove.PointCloud, camera frame, RGB when the GraspNet root is given
OBJECTS = "/scene/objects"  # foxglove.SceneUpdate, one entity per object model (TriangleListPrimitive)
GRASPS = "/grasps"  # foxglove.SceneUpdate, one entity per grasp (the gripper's boxes)
GRAPHS = "/grasps/graphs"  # foxglove.SceneUpdate, one entity per grasp graph (nodes + kNN edges)
TF = "/tf"  # foxglove.FrameTransform
TABLE_FRAME = "table"
CAMERA_FRAME = "camera"
MAX_MODEL_TRIANGLES = 4000  # object meshes are decimated to at most this many triangles for display


def object_frame(object_id: int) -> str:
    return f"object_{int(object_id):03d}"


@dataclass(frozen=True, kw_only=True)
class SceneContext:
    """One frame's surroundings: cloud (camera frame), its colours, object poses/meshes, camera pose."""

    points: np.ndarray
    rgb: np.ndarray | None = None  # (N, 3) uint8
    object_poses: dict[int, np.ndarray] = field(default_factory=dict)  # T_cam<-obj
    meshes: dict[int, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)  # vertices, faces (object frame)
    camera_pose_table: np.ndarray | None = None  # T_table<-cam
    source: str = "graph nodes"


def decimate(vertices: np.ndarray, faces: np.ndarray, max_triangles: int) -> tuple[np.ndarray, np.ndarray]:
    """Vertex-clustering decimation (open3d) of a mesh with more than max_triangles faces; display only.

    The cluster size starts at 1/40 of the largest extent and doubles until the mesh is small enough
    (quadric decimation looks better but costs seconds per GraspNet model).
    """
    v, f = np.asarray(vertices, np.float64), np.asarray(faces, np.int64)
    if len(f) <= max_triangles or len(v) == 0:
        return v, f
    o3d = load_open3d()

    mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(v), o3d.utility.Vector3iVector(f.astype(np.int32)))
    voxel = float(np.ptp(v, axis=0).max()) / 40
    while True:
        small = mesh.simplify_vertex_clustering(voxel_size=voxel)
        if len(small.triangles) <= max_triangles or voxel > 1.0:
            return np.asarray(small.vertices), np.asarray(small.triangles, np.int64)
        voxel *= 2


def frame_context(frame, root, *, max_triangles: int = MAX_MODEL_TRIANGLES, models: bool = True) -> SceneContext:
    """The RGB workspace cloud, object poses and (decimated) meshes of a GraspNet Frame."""
    cloud = frame.point_cloud(mask="workspace")
    rgb = np.clip(np.rint(np.asarray(cloud.colors) * 255), 0, 255).astype(np.uint8)
    ctx = SceneContext(points=np.asarray(cloud.points, np.float32), rgb=rgb, object_poses=dict(frame.object_poses),
                       camera_pose_table=np.asarray(frame.camera_pose_table, np.float64), source="GraspNet root")
    if models:
        for oid in ctx.object_poses:
            mesh = root.model(oid).mesh
            ctx.meshes[int(oid)] = decimate(np.asarray(mesh.vertices), np.asarray(mesh.faces), max_triangles)
    return ctx


def write_scene(writer, ns: int, ctx: SceneContext, *, grasps: SceneUpdate, graphs: SceneUpdate | None,
                grasp_frames: dict[str, np.ndarray], replace: bool = False) -> None:
    """Cloud, object models, grasps, graphs and every /tf frame of one scene at time ns.

    grasp_frames: frame name -> T_cam<-gripper (the frames the graph entities are drawn in).
    replace: first delete the entities of earlier scenes on the same topics (multi-scene files).
    """
    from gtg_data.views.entities import add_model_entity, delete_all, rgb_point_cloud

    if ctx.camera_pose_table is not None:
        writer.proto(TF, fx.frame_transform(ctx.camera_pose_table, ns, parent=TABLE_FRAME, child=CAMERA_FRAME), ns)
    for oid, T in ctx.object_poses.items():
        writer.proto(TF, fx.frame_transform(T, ns, parent=CAMERA_FRAME, child=object_frame(oid)), ns)
    for name, T in grasp_frames.items():
        writer.proto(TF, fx.frame_transform(T, ns, parent=CAMERA_FRAME, child=name), ns)
    writer.proto(POINTS, rgb_point_cloud(ctx.points, ctx.rgb, ns=ns, frame_id=CAMERA_FRAME), ns)
    objects = SceneUpdate()
    if replace:
        delete_all(objects, ns)
    for oid, (v, f) in ctx.meshes.items():
        add_model_entity(objects, oid, vertices=v, faces=f, ns=ns, frame_id=object_frame(oid), metadata={"object_id": int(oid)})
    writer.proto(OBJECTS, objects, ns)
    for topic, upd in ((GRASPS, grasps), (GRAPHS, graphs)):
        if upd is None:
            continue
        if replace:  # deletions of a SceneUpdate apply before its entities
            delete_all(upd, ns)
        writer.proto(topic, upd, ns)


def grasp_transforms(grasps, names) -> dict[str, np.ndarray]:
    """name -> T_cam<-gripper (4x4) for every grasp."""
    T = np.tile(np.eye(4), (len(grasps), 1, 1))
    T[:, :3, :3] = grasps.rotations
    T[:, :3, 3] = grasps.translations
    return dict(zip(names, T))
