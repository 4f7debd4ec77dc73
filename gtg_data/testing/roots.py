"""A HAND-BUILT two-box GraspNet root with dense labels, for the mismatch analysis (tests and benchmarks).

Box A (4 x 4 x 6 cm) stands on the table; box B (4 x 4 x 3 cm) stands 4 cm behind A's -x face. Two side
grasps approach A along +x (closing along y, width 6 cm, depth 2 cm):
  * "hit" at height 1.5 cm: fingers and palm are free, but a wrist stem 3-7 cm behind the grasp point
    enters B -> the evaluator gripper finds it feasible, the full-body gripper finds a stem collision;
  * "clear" at height 4.5 cm: the stem passes over B -> feasible for both grippers.
Both are labelled valid (mu = 0.1, no scene collision) by hand; every other entry is mu = -1.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import cv2
import numpy as np
import scipy.io
import trimesh

from gtg_data.geometry import invert_transform, make_transform, matrix_to_quat_wxyz
from gtg_data.graspnet.approach_views import fibonacci_views, viewpoint_to_matrix

VIEW, ANGLE, DEPTH = 0, 0, 1  # the dense entry of the designed grasps (depth index 1 = 0.02 m)
WIDTH = 0.06
A_EXT, B_EXT = (0.04, 0.04, 0.06), (0.04, 0.04, 0.03)
A_CENTRE, B_CENTRE = (0.0, 0.0, 0.031), (-0.08, 0.0, 0.016)  # table frame, 1 mm above the table top
POINT_HIT, POINT_CLEAR = 0, 1


def _box_mesh(extents, R_obj_local):
    m = trimesh.creation.box(extents)
    v, f = trimesh.remesh.subdivide_to_size(m.vertices, m.faces, max_edge=0.003)
    m = trimesh.Trimesh(v, f)
    m.apply_transform(make_transform(R_obj_local, np.zeros(3)))
    return m


def _write_model(root, oid, mesh):
    d = root / "models" / f"{oid:03d}"
    d.mkdir(parents=True)
    (d / "nontextured.ply").write_bytes(mesh.export(file_type="ply", encoding="binary"))
    (d / "textured.obj").write_text(mesh.export(file_type="obj", include_normals=False, include_texture=False))


def _labels(points_obj, mu_valid):
    n = len(points_obj)
    offsets = np.zeros((n, 300, 12, 4, 3), np.float32)
    offsets[..., 0] = (np.arange(12) * np.pi / 12)[None, None, :, None]
    offsets[..., 1] = ((np.arange(4) + 1) * 0.01)[None, None, None, :]
    offsets[..., 2] = WIDTH
    scores = np.full((n, 300, 12, 4), -1.0, np.float32)
    for p, mu in mu_valid.items():
        scores[p, VIEW, ANGLE, DEPTH] = mu
    return {"points": np.asarray(points_obj, np.float32), "offsets": offsets, "scores": scores,
            "collision": np.zeros((n, 300, 12, 4), bool)}


def build_root(tmp_path, *, frames=(0,), missing_label_for=None, bad_scores_shape=False):
    """A tiny GraspNet-layout root with scene 0 (objects 0 = A, 1 = B) seen by the kinect from above."""
    root = tmp_path / "root"
    cam_dir = root / "scenes" / "scene_0000" / "kinect"
    for sub in ("depth", "meta", "annotations"):
        (cam_dir / sub).mkdir(parents=True)
    (root / "scenes" / "scene_0000" / "object_id_list.txt").write_text("0\n1\n")
    # grasp frame of the designed entry, in A's object frame; A's pose maps it exactly onto
    # approach +x, closing +y of the table
    R_grasp = viewpoint_to_matrix(-fibonacci_views()[[VIEW]], ANGLE * np.pi / 12)[0].astype(np.float64)
    R_A = R_grasp.T  # T_table<-A rotation
    T_table_A = make_transform(R_A, A_CENTRE)
    T_table_B = make_transform(np.eye(3), B_CENTRE)
    _write_model(root, 0, _box_mesh(A_EXT, R_A.T))
    _write_model(root, 1, _box_mesh(B_EXT, np.eye(3)))
    # points on A's -x face at table heights 1.5 cm and 4.5 cm, and one on its top (no valid entry)
    local = np.array([[-0.02, 0, 0.015 - 0.031], [-0.02, 0, 0.045 - 0.031], [0, 0, 0.03]])
    gl = root / "grasp_label"
    gl.mkdir()
    if missing_label_for != 0:
        np.savez_compressed(gl / "000_labels.npz", **_labels(local @ R_A, {POINT_HIT: 0.1, POINT_CLEAR: 0.1}))
    lab_b = _labels(np.array([[0.02, 0, 0.0], [0, 0, 0.015]]), {})
    if bad_scores_shape:
        lab_b["scores"] = lab_b["scores"][:, :299]
    if missing_label_for != 1:
        np.savez_compressed(gl / "001_labels.npz", **lab_b)
    cl = root / "collision_label" / "scene_0000"
    cl.mkdir(parents=True)
    np.savez_compressed(cl / "collision_labels.npz", np.zeros((3, 300, 12, 4), bool), np.zeros((2, 300, 12, 4), bool))
    # camera: looking straight down from 0.6 m, slightly turned per frame
    K = np.array([[631.5, 0, 640.0], [0, 631.2, 360.0], [0, 0, 1]])
    np.save(cam_dir / "camK.npy", K)
    cam0 = make_transform(np.diag([1.0, -1.0, -1.0]), (0, 0, 0.6))
    np.save(cam_dir / "cam0_wrt_table.npy", cam0)
    poses = []
    for i in range(max(frames) + 1):
        c, s = np.cos(0.2 * i), np.sin(0.2 * i)
        poses.append(make_transform([[c, -s, 0], [s, c, 0], [0, 0, 1]], (0.01 * i, 0, 0)))
    np.save(cam_dir / "camera_poses.npy", np.stack(poses))
    for f in frames:
        cv2.imwrite(str(cam_dir / "depth" / f"{f:04d}.png"), np.zeros((720, 1280), np.uint16))
        T_cam_table = invert_transform(cam0 @ poses[f])
        T = {0: T_cam_table @ T_table_A, 1: T_cam_table @ T_table_B}
        scipy.io.savemat(cam_dir / "meta" / f"{f:04d}.mat", {
            "intrinsic_matrix": K, "factor_depth": np.array([[1000.0]]), "cls_indexes": np.array([[1, 2]]),
            "poses": np.stack([T[0][:3], T[1][:3]], axis=2).astype(np.float32)})
        scene_el = ET.Element("scene")
        for oid in (0, 1):
            obj = ET.SubElement(scene_el, "obj")
            q = matrix_to_quat_wxyz(T[oid][:3, :3])
            for tag, text in (("obj_id", str(oid)), ("obj_name", f"box{oid}"), ("obj_path", "-"),
                              ("pos_in_world", " ".join(f"{x:.9f}" for x in T[oid][:3, 3])),
                              ("ori_in_world", " ".join(f"{x:.12f}" for x in q))):
                ET.SubElement(obj, tag).text = text
        ET.ElementTree(scene_el).write(cam_dir / "annotations" / f"{f:04d}.xml")
    return root
