"""GraspNet reader: the real example frame, splits, and every documented bad input."""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
import scipy.io

from gtg_data.errors import GraspNetFormatError
from gtg_data.graspnet import (
    CAMERAS,
    IMAGE_SIZE,
    SPLITS,
    GraspNetRoot,
    baseline_workspace_mask,
    fibonacci_views,
    load_frame_dir,
    split_scene_ids,
)

EXAMPLE_IDS = [0, 2, 5, 8, 22, 26, 51, 61, 38]


# --- the real example frame -----------------------------------------------------------------------------
def test_example_frame_meta(graspnet_example_dir):
    f = load_frame_dir(graspnet_example_dir)
    K = f.intrinsics
    np.testing.assert_allclose([K[0, 0], K[1, 1], K[0, 2], K[1, 2]],
                               [631.54864502, 631.20751953, 638.43517329, 366.49904066], atol=1e-6)
    assert f.factor_depth == 1000.0
    assert f.object_ids.tolist() == EXAMPLE_IDS
    assert sorted(f.object_poses) == sorted(EXAMPLE_IDS)
    for T in f.object_poses.values():
        assert T.shape == (4, 4)
        np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-5)
        assert 0.39 <= T[2, 3] <= 0.51
    np.testing.assert_allclose(f.object_poses[0][:3, 3], [0.1117, 0.0326, 0.4197], atol=1e-6)
    assert f.meta["poses"].shape == (3, 4, 9)


def test_example_frame_images_and_cloud(graspnet_example_dir):
    f = load_frame_dir(graspnet_example_dir)
    assert f.depth_raw.dtype == np.uint16 and f.depth_raw.shape == (720, 1280)
    assert f.depth.dtype == np.float32 and f.depth_raw[360, 640] == 477
    np.testing.assert_allclose(f.depth[360, 640], 0.477, atol=1e-7)
    assert f.rgb.shape == (720, 1280, 3) and f.rgb[360, 640].tolist() == [32, 145, 221]  # RGB order, not BGR
    ws = f.workspace_mask
    assert ws.sum() == 529920 and ws[:, 242:978].all() and not ws[:, :242].any() and not ws[:, 978:].any()
    pc = f.point_cloud(mask="workspace")
    # counted once by hand from the files: 513,688 of the 529,920 mask pixels have depth
    assert len(pc) == 513688
    np.testing.assert_allclose(pc.points.min(0), [-0.35906, -0.24038, 0.302], atol=1e-4)
    np.testing.assert_allclose(pc.points.max(0), [0.82113, 0.85915, 1.59], atol=1e-4)
    np.testing.assert_allclose(np.median(pc.points[:, 2]), 0.451, atol=1e-6)
    assert pc.colors.dtype == np.float32 and 0 <= pc.colors.min() and pc.colors.max() <= 1
    assert (pc.labels == -1).all()  # no label image in the demo layout
    # pixel bookkeeping: back-project one pixel by hand
    r, c = pc.pixels[1000]
    K = f.intrinsics
    z = f.depth_raw[r, c] / 1000.0
    np.testing.assert_allclose(pc.points[1000], [(c - K[0, 2]) * z / K[0, 0], (r - K[1, 2]) * z / K[1, 1], z], rtol=1e-5)
    assert len(f.point_cloud(mask=None)) == 825160
    with pytest.raises(GraspNetFormatError, match="no label image"):
        f.point_cloud(mask="objects")
    with pytest.raises(ValueError, match="mask"):
        f.point_cloud(mask="table")


def test_load_frame_dir_missing_file(tmp_path, graspnet_example_dir):
    for name in ("color.png", "meta.mat"):
        shutil.copy(graspnet_example_dir / name, tmp_path / name)
    with pytest.raises(GraspNetFormatError, match="depth.png"):
        load_frame_dir(tmp_path)
    with pytest.raises(ValueError, match="camera"):
        load_frame_dir(graspnet_example_dir, camera="primesense")


# --- constants ----------------------------------------------------------------------------------------
def test_splits_and_constants():
    assert list(SPLITS["train"]) == list(range(100))
    assert split_scene_ids("test") == list(range(100, 190))
    assert (SPLITS["test_seen"][0], SPLITS["test_seen"][-1]) == (100, 129)
    assert (SPLITS["test_similar"][0], SPLITS["test_similar"][-1]) == (130, 159)
    assert (SPLITS["test_novel"][0], SPLITS["test_novel"][-1]) == (160, 189)
    assert CAMERAS == ("kinect", "realsense") and IMAGE_SIZE == (1280, 720)
    with pytest.raises(ValueError, match="split"):
        split_scene_ids("val")
    assert fibonacci_views().shape == (300, 3)  # views.py re-exported


def test_baseline_workspace_mask_rule():
    """Box of the object points in the table frame, +0.02 on each side; depth-less pixels excluded."""
    K = np.array([[600.0, 0, 640], [0, 600.0, 360], [0, 0, 1]])
    depth = np.full((720, 1280), 0.5, np.float32)
    label = np.zeros((720, 1280), np.int32)
    label[300:400, 600:700] = 3
    depth[300:400, 600:700] = 0.45
    label[0, 0] = 3
    depth[0, 0] = 0.0  # an object pixel without depth must not stretch the box
    m = baseline_workspace_mask(depth, label, K, T_table_cam=np.eye(4))
    assert m[300:400, 600:700].all()
    # table pixels at z = 0.5 are 0.05 behind the objects: outside the +0.02 box
    assert not m[200, 640] and m.sum() == 100 * 100
    d2 = depth.copy()
    d2[d2 == 0.5] = 0.465  # now within 0.02 of the objects' z, and inside the x/y range only near them
    m2 = baseline_workspace_mask(d2, label, K, T_table_cam=np.eye(4))
    x_lim = (700 - 1 - 640) * 0.45 / 600 + 0.02
    cols = np.nonzero(m2[350])[0]
    assert m2.sum() > m.sum() and np.all(np.abs((cols - 640) * 0.465 / 600) < x_lim + 1e-9)
    assert not baseline_workspace_mask(depth, np.zeros_like(label), K, T_table_cam=np.eye(4)).any()


def test_baseline_workspace_mask_keeps_depth_holes_inside_the_workspace():
    """Missing depth inside the workspace's image footprint is in the mask (so it can be inpainted),
    missing depth far outside it is not, and fill_holes=False restores the baseline's plain rule."""
    K = np.array([[600.0, 0, 640], [0, 600.0, 360], [0, 0, 1]])
    depth = np.full((720, 1280), 0.5, np.float32)
    label = np.zeros((720, 1280), np.int32)
    label[300:400, 600:700] = 3
    depth[300:400, 600:700] = 0.45
    depth[340:350, 640:650] = 0.0  # a hole inside the object region
    depth[10:20, 10:20] = 0.0  # a hole far away
    m = baseline_workspace_mask(depth, label, K, T_table_cam=np.eye(4))
    assert m[340:350, 640:650].all()
    assert not m[10:20, 10:20].any()
    plain = baseline_workspace_mask(depth, label, K, T_table_cam=np.eye(4), fill_holes=False)
    assert not plain[340:350, 640:650].any() and (m & ~plain).sum() == 100


# --- bad input on a synthesized root ------------------------------------------------------------------
@pytest.fixture
def bad_root(synth_root, tmp_path) -> Path:
    """A private copy of scene 0 (kinect only) of the session root, to corrupt."""
    src = synth_root / "scenes" / "scene_0000"
    dst = tmp_path / "root" / "scenes" / "scene_0000"
    shutil.copytree(src, dst, ignore=shutil.ignore_patterns("realsense"))
    return tmp_path / "root"


def _frame(root):
    return GraspNetRoot(root).scene(0).camera("kinect").frame(0)


def _cam(root):
    return root / "scenes" / "scene_0000" / "kinect"


def test_bad_root_and_ids(tmp_path, bad_root):
    with pytest.raises(GraspNetFormatError, match="no scenes/ folder"):
        GraspNetRoot(tmp_path / "nothing")
    root = GraspNetRoot(bad_root)
    assert root.scene_ids == [0]
    with pytest.raises(ValueError, match="outside 0..189"):
        root.scene(190)
    with pytest.raises(ValueError, match="outside 0..189"):
        root.scene(-1)
    with pytest.raises(GraspNetFormatError, match="scene_0005") as exc:
        root.scene(5)
    assert exc.value.path.name == "scene_0005"
    with pytest.raises(ValueError, match="unknown camera"):
        root.scene(0).camera("azure")
    with pytest.raises(GraspNetFormatError, match="realsense"):
        root.scene(0).camera("realsense")  # not copied
    with pytest.raises(GraspNetFormatError, match="0007.png"):
        root.scene(0).camera("kinect").frame(7)
    (bad_root / "scenes" / ".scene_0003.partial-99").mkdir()  # a half-written scene is not listed
    assert root.scene_ids == [0]


def test_missing_and_unreadable_images(bad_root):
    (_cam(bad_root) / "rgb" / "0000.png").unlink()
    with pytest.raises(GraspNetFormatError, match=r"rgb/0000.png: file not found"):
        _ = _frame(bad_root).rgb
    (_cam(bad_root) / "depth" / "0000.png").write_bytes(b"not a png at all")
    with pytest.raises(GraspNetFormatError, match=r"depth/0000.png: unreadable image"):
        _ = _frame(bad_root).depth


def test_wrong_size_and_dtype(bad_root):
    cv2.imwrite(str(_cam(bad_root) / "label" / "0000.png"), np.zeros((480, 640), np.uint8))
    with pytest.raises(GraspNetFormatError, match=r"label/0000.png: label image has shape \(480, 640\)"):
        _ = _frame(bad_root).label
    cv2.imwrite(str(_cam(bad_root) / "depth" / "0000.png"), np.zeros((720, 1280), np.uint8))
    with pytest.raises(GraspNetFormatError, match=r"depth/0000.png: depth image has dtype uint8"):
        _ = _frame(bad_root).depth_raw
    cv2.imwrite(str(_cam(bad_root) / "rgb" / "0000.png"), np.zeros((720, 1280), np.uint8))
    with pytest.raises(GraspNetFormatError, match=r"rgb/0000.png: rgb image has shape"):
        _ = _frame(bad_root).rgb


def test_meta_problems(bad_root):
    path = _cam(bad_root) / "meta" / "0000.mat"
    meta = scipy.io.loadmat(str(path))
    scipy.io.savemat(str(path), {k: v for k, v in meta.items() if k not in ("factor_depth",) and not k.startswith("__")})
    with pytest.raises(GraspNetFormatError, match=r"meta/0000.mat: meta file lacks key\(s\) \['factor_depth'\]"):
        _ = _frame(bad_root).intrinsics
    meta["poses"] = meta["poses"][:, :, :-1]
    scipy.io.savemat(str(path), {k: v for k, v in meta.items() if not k.startswith("__")})
    with pytest.raises(GraspNetFormatError, match="poses has shape"):
        _ = _frame(bad_root).object_ids
    path.write_bytes(b"garbage")
    with pytest.raises(GraspNetFormatError, match="unreadable MATLAB file"):
        _ = _frame(bad_root).meta


def test_xml_problems(bad_root):
    import xml.etree.ElementTree as ET

    path = _cam(bad_root) / "annotations" / "0000.xml"
    text = path.read_text()
    ids = GraspNetRoot(bad_root).scene(0).object_ids
    path.write_text(text.replace("</scene>", ""))
    with pytest.raises(GraspNetFormatError, match=r"annotations/0000.xml: malformed XML"):
        _ = _frame(bad_root).object_poses
    # children are taken by position: renamed tags still read the same poses
    path.write_text(text.replace("obj_id>", "identifier>").replace("ori_in_world>", "q>"))
    good = _frame(bad_root).object_poses
    assert sorted(good) == sorted(ids)
    tree = ET.ElementTree(ET.fromstring(text))
    list(tree.getroot())[0][4].text = "1 0 zero 0"
    tree.write(str(path))
    with pytest.raises(GraspNetFormatError, match="object #0: non-numeric"):
        _ = _frame(bad_root).object_poses
    tree = ET.ElementTree(ET.fromstring(text))
    obj = list(tree.getroot())[1]
    obj.remove(obj[2])
    tree.write(str(path))
    with pytest.raises(GraspNetFormatError, match="object #1 has 4 children"):
        _ = _frame(bad_root).object_poses


def test_npy_and_list_problems(bad_root):
    np.save(_cam(bad_root) / "camera_poses.npy", np.zeros((2, 3, 4)))
    with pytest.raises(GraspNetFormatError, match=r"camera_poses.npy: camera_poses has shape \(2, 3, 4\)"):
        _ = _frame(bad_root).camera_pose_table
    (_cam(bad_root) / "cam0_wrt_table.npy").unlink()
    with pytest.raises(GraspNetFormatError, match="cam0_wrt_table.npy: file not found"):
        _ = GraspNetRoot(bad_root).scene(0).camera("kinect").cam0_wrt_table
    with pytest.raises(GraspNetFormatError, match="collision_labels.npz: file not found"):
        GraspNetRoot(bad_root).scene(0).collision_label(0)
    (bad_root / "scenes" / "scene_0000" / "object_id_list.txt").write_text("3\nseven\n")
    with pytest.raises(GraspNetFormatError, match="line 2 is not an integer"):
        _ = GraspNetRoot(bad_root).scene(0).object_ids
    with pytest.raises(GraspNetFormatError, match="models/"):
        _ = GraspNetRoot(bad_root).model(3).points
    with pytest.raises(GraspNetFormatError, match="003_labels.npz"):
        GraspNetRoot(bad_root).grasp_label(3)


def test_lazy_labels(tmp_path, bad_root):
    """grasp_label / collision_label files are read per array, with allow_pickle=False."""
    n = 5
    rng = np.random.default_rng(0)
    (bad_root / "grasp_label").mkdir()
    np.savez(bad_root / "grasp_label" / "004_labels.npz", points=rng.random((n, 3)),
             offsets=rng.random((n, 300, 12, 4, 3)), scores=rng.random((n, 300, 12, 4)),
             collision=np.zeros((n, 300, 12, 4), bool))
    gl = GraspNetRoot(bad_root).grasp_label(4)
    assert gl.points.dtype == np.float32 and gl.points.shape == (n, 3)
    assert gl.scores.shape == (n, 300, 12, 4) and gl.offsets.shape == (n, 300, 12, 4, 3)
    ids = GraspNetRoot(bad_root).scene(0).object_ids
    d = bad_root / "collision_label" / "scene_0000"
    d.mkdir(parents=True)
    np.savez(d / "collision_labels.npz", *[np.full((i + 2, 300, 12, 4), i % 2 == 1) for i in range(len(ids))])
    scene = GraspNetRoot(bad_root).scene(0)
    c1 = scene.collision_label(1)
    assert c1.shape == (3, 300, 12, 4) and c1.dtype == bool and c1.all()
    assert not scene.collision_label(0).any()
    with pytest.raises(ValueError, match="position"):
        scene.collision_label(len(ids))
    np.savez(bad_root / "grasp_label" / "005_labels.npz", points=np.array([object()], dtype=object))
    with pytest.raises(GraspNetFormatError, match="005_labels.npz"):
        _ = GraspNetRoot(bad_root).grasp_label(5).points
