"""Writers of the GraspNet file formats (graspnet.md §a), used by the synthesizer."""

from __future__ import annotations

import os
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

import cv2
import numpy as np
import scipy.io
import trimesh

from gtg_data.geometry import matrix_to_quat_wxyz
from gtg_data.graspnet.constants import IMAGE_SIZE
from gtg_data.graspnet.sdf import SDF_DIM, SDF_PADDING, sdf_from_mesh, write_sdf

POSE_DECIMALS = 4  # GraspNet writes XML positions/quaternions and meta translations with 4 decimals (§a.3, §a.4)
FRAME_FOLDERS = ("rgb", "depth", "label", "meta", "annotations")


def _check_image(img: np.ndarray, channels: int) -> None:
    W, H = IMAGE_SIZE
    want = (H, W, 3) if channels == 3 else (H, W)
    if img.shape != want:
        raise ValueError(f"image of shape {img.shape}, expected {want}")


def write_png(path: Path, img: np.ndarray) -> None:
    """Write a PNG; a 3-channel image is given in RGB order."""
    _check_image(img, 3 if img.ndim == 3 else 1)
    out = cv2.cvtColor(img, cv2.COLOR_RGB2BGR) if img.ndim == 3 else img
    if not cv2.imwrite(str(path), out):
        raise OSError(f"{path}: could not write PNG")


def depth_to_png(depth_m: np.ndarray, factor_depth: float = 1000.0) -> np.ndarray:
    """Metres -> uint16 in 1/factor_depth units (mm), 0 where missing or out of range."""
    d = np.rint(np.asarray(depth_m) * factor_depth)
    d[(d < 0) | (d > 65535) | ~np.isfinite(d)] = 0
    return d.astype(np.uint16)


def label_to_png(label: np.ndarray) -> np.ndarray:
    """uint8 like GraspNet's label PNGs; uint16 if an id + 1 exceeds 255."""
    return label.astype(np.uint8 if label.max(initial=0) <= 255 else np.uint16)


def rounded_pose(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(translation, quaternion w x y z) rounded to 4 decimals, as written to the XML."""
    return np.round(T[:3, 3], POSE_DECIMALS), np.round(matrix_to_quat_wxyz(T[:3, :3]), POSE_DECIMALS)


def write_meta(path: Path, K: np.ndarray, factor_depth: float, obj_ids: list[int], poses_cam: list[np.ndarray]) -> None:
    """meta/NNNN.mat with the four keys the repos read (§a.3): float64 K, (1,1) factor_depth, (1,K) int64
    cls_indexes (id + 1), (3,4,K) float32 poses (rotation unrounded, translation with 4 decimals)."""
    poses = np.zeros((3, 4, len(obj_ids)), np.float32)
    for i, T in enumerate(poses_cam):
        poses[:, :3, i] = T[:3, :3]
        poses[:, 3, i] = np.round(T[:3, 3], POSE_DECIMALS)
    scipy.io.savemat(
        str(path),
        {
            "intrinsic_matrix": np.asarray(K, np.float64),
            "factor_depth": np.array([[factor_depth]], np.float64),
            "cls_indexes": np.asarray(obj_ids, np.int64).reshape(1, -1) + 1,
            "poses": poses,
        },
    )


def write_annotation_xml(path: Path, obj_ids: list[int], names: list[str], poses_cam: list[np.ndarray]) -> None:
    """annotations/NNNN.xml: <scene><obj> obj_id, obj_name, obj_path, pos_in_world, ori_in_world (§a.4)."""
    scene = ET.Element("scene")
    for oid, name, T in zip(obj_ids, names, poses_cam):
        t, q = rounded_pose(T)
        obj = ET.SubElement(scene, "obj")
        ET.SubElement(obj, "obj_id").text = str(int(oid))
        ET.SubElement(obj, "obj_name").text = name
        ET.SubElement(obj, "obj_path").text = f"models/{int(oid):03d}/textured.obj"
        ET.SubElement(obj, "pos_in_world").text = " ".join(f"{x:.4f}" for x in t)
        ET.SubElement(obj, "ori_in_world").text = " ".join(f"{x:.4f}" for x in q)
    ET.indent(scene)
    ET.ElementTree(scene).write(str(path), encoding="utf-8", xml_declaration=True)


def write_model(models_dir: Path, obj_id: int, mesh: trimesh.Trimesh, *, sdf_dim: int | None = SDF_DIM,
                sdf_padding: int = SDF_PADDING) -> Path:
    """models/XXX/nontextured.ply (binary; its vertices are the point model), textured.obj and textured.sdf
    (SDFGen text at dex-net's dim/padding, the evaluator's contact geometry; sdf_dim=None skips it), written
    to a temporary folder and renamed into place. An existing complete model folder is kept as it is; one
    lacking only textured.sdf gets it added."""
    final = models_dir / f"{obj_id:03d}"
    if (final / "nontextured.ply").is_file() and (final / "textured.obj").is_file():
        if sdf_dim is not None and not (final / "textured.sdf").is_file():
            m = trimesh.Trimesh(np.asarray(mesh.vertices, np.float32).astype(np.float64), mesh.faces, process=False)
            write_sdf(final / "textured.sdf", sdf_from_mesh(m, dim=sdf_dim, padding=sdf_padding, source=str(final)))
        return final
    models_dir.mkdir(parents=True, exist_ok=True)
    tmp = models_dir / f".{obj_id:03d}.partial-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    m = trimesh.Trimesh(np.asarray(mesh.vertices, np.float32).astype(np.float64), mesh.faces, process=False)
    (tmp / "nontextured.ply").write_bytes(m.export(file_type="ply", encoding="binary"))
    (tmp / "textured.obj").write_text(m.export(file_type="obj", include_normals=False, include_texture=False))
    if sdf_dim is not None:  # from the mesh as written (float32 vertices), as SDFGen reads textured.obj
        write_sdf(tmp / "textured.sdf", sdf_from_mesh(m, dim=sdf_dim, padding=sdf_padding, source=str(final)))
    if final.exists():  # incomplete leftover
        shutil.rmtree(final)
    os.replace(tmp, final)
    return final
