"""Pictures (grippers on the image, fixed score scale, class shares, best epochs) and GPG's sample_on."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.colors import to_rgb

from gtg_data.candidates.plot import CLASS_COLOURS, SCORE_RANGE, gripper_outlines, plot_grasps, project
from gtg_data.grasp import GraspArray
from gtg_data.graspnet import GraspNetRoot
from gtg_data.testing.images import colour_pixels, read_png, saturated


def _grasps(n=12, z=0.5, seed=0):
    rng = np.random.default_rng(seed)
    a = np.zeros((n, 17), np.float32)
    a[:, 0] = rng.uniform(-0.3, -0.25, n)  # a narrow score range: the colour scale must stay -1..1
    a[:, 1], a[:, 2], a[:, 3] = 0.05, 0.02, 0.02
    a[:, 4:13] = np.eye(3).ravel()
    a[:, 13:16] = np.c_[rng.uniform(-0.1, 0.1, (n, 2)), np.full(n, z)]
    return GraspArray(a)


def test_projection_and_plots(tmp_path):
    K = np.array([[600.0, 0, 640], [0, 600.0, 360], [0, 0, 1]])
    uv = project(np.array([[0, 0, 0.5], [0.1, -0.05, 0.5], [0, 0, -1.0]]), K)
    np.testing.assert_allclose(uv[:2], [[640, 360], [760, 300]])
    assert np.isnan(uv[2]).all()  # behind the camera
    g = _grasps()
    lines = gripper_outlines(g)
    np.testing.assert_allclose(np.linalg.norm(lines[:, 0] - lines[:, 3], axis=1), 0.05, rtol=1e-6)  # jaw width
    rgb = np.full((720, 1280, 3), 120, np.uint8)
    p = plot_grasps(tmp_path / "s.png", g, rgb=rgb, K=K, select=np.arange(5), color_by="score", values=g.scores)
    assert saturated(read_png(p), 0.35) > 300  # the 5 selected grippers in score colours on the grey image
    cls = np.array([0, 1, 2] * 4)
    plot_grasps(tmp_path / "c.png", g, points=np.random.default_rng(0).normal(size=(500, 3)), color_by="class",
                values=cls)
    c = read_png(tmp_path / "c.png")
    for code, colour in CLASS_COLOURS.items():  # each class's own colour is drawn
        assert colour_pixels(c, to_rgb(colour[1]), 0.08) > 20, code
    with pytest.raises(ValueError, match="color_by"):
        plot_grasps(tmp_path / "x.png", g, color_by="heat", values=g.scores)
    with pytest.raises(ValueError, match="colour values"):
        plot_grasps(tmp_path / "x.png", g, color_by="score", values=g.scores[:3])
    assert SCORE_RANGE == (-1.0, 1.0)


def test_class_shares_and_best_epoch(tmp_path):
    from gtg_data.plots.histogram import class_share_text as _class_share_text
    from gtg_data.plots.histogram import plot_score_histogram
    from gtg_data.train.metrics import plot_loss_curves

    stats = {"class_counts": {"kinect": {"collision": 6, "low_quality": 3, "feasible": 1},
                              "realsense": {"collision": 0, "low_quality": 0, "feasible": 0},
                              "all": {"collision": 6, "low_quality": 3, "feasible": 1}},
             "score_histogram": {"bin_edges": np.linspace(-1, 1, 11).tolist(), "kinect": [6, 0, 0, 0, 3, 0, 0, 0, 1, 0]}}
    text = _class_share_text(stats)
    assert text == "kinect: collision 60.0 %, low_quality 30.0 %, feasible 10.0 % (n=10)"  # one camera: no "all"
    both = {"class_counts": {**stats["class_counts"], "realsense": {"collision": 1, "low_quality": 0, "feasible": 1},
                             "all": {"collision": 7, "low_quality": 3, "feasible": 2}}}
    assert _class_share_text(both).splitlines()[-1] == "all: collision 58.3 %, low_quality 25.0 %, feasible 16.7 % (n=12)"
    plot_score_histogram(stats, tmp_path / "h.png")
    assert saturated(read_png(tmp_path / "h.png")) > 1000  # the kinect bars
    rows = [{"epoch": e, "train_mse": 1 / (e + 1), "val_mse": v} for e, v in enumerate([0.5, 0.3, 0.35, float("nan")])]
    plot_loss_curves(tmp_path / "l.png", {"member 0": rows})
    assert saturated(read_png(tmp_path / "l.png")) > 300  # the two curves


def test_sample_on_objects(synth_root):
    from gtg_data.candidates import (
        DualCloudConfig,
        GPGConfig,
        cloud_from_depth,
        dual_cloud_candidates,
        prepare_cloud,
    )
    from gtg_data.candidates.sampling import object_point_mask

    with pytest.raises(ValueError, match="sample_on"):
        GPGConfig(sample_on="table")
    f = GraspNetRoot(synth_root).scene(0).camera("kinect").frame(0)
    cloud = prepare_cloud(cloud_from_depth(f.depth, f.intrinsics, f.workspace_mask))
    K = f.intrinsics
    keep = object_point_mask(cloud.points, table_pose=f.camera_pose_table, K=K, workspace_mask=f.workspace_mask)
    uv = np.rint(project(cloud.points, K)).astype(int)
    on_obj = f.label[uv[:, 1].clip(0, 719), uv[:, 0].clip(0, 1279)] > 0
    assert on_obj[keep].mean() > 0.95 and on_obj[~keep].mean() < 0.3  # samples go to the objects (left: bottoms, edges)
    fitted = object_point_mask(cloud.points, K=K, workspace_mask=f.workspace_mask)  # RANSAC plane instead of the pose
    assert (fitted == keep).mean() > 0.8, (fitted == keep).mean()

    def share_on_objects(sample_on):
        cfg = DualCloudConfig(gpg=GPGConfig(num_samples=60, sample_on=sample_on))
        cs = dual_cloud_candidates(f.depth, K, f.workspace_mask, config=cfg, seed=0, table_pose=f.camera_pose_table)
        t = cs.grasps.translations + 0.02 * cs.grasps.rotations[:, :, 0]  # 2 cm along the approach: inside
        px = np.rint(project(t, K)).astype(int)
        return len(cs), (f.label[px[:, 1].clip(0, 719), px[:, 0].clip(0, 1279)] > 0).mean()

    n_cloud, s_cloud = share_on_objects("cloud")
    n_obj, s_obj = share_on_objects("objects")
    assert n_obj > 0 and s_obj > s_cloud
