"""Tests of grasp NMS (graspnetAPI semantics), depth inpainting, dual-cloud merging and the 4-DoF generator."""

from __future__ import annotations

import logging

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from gtg_data.candidates import (
    DualCloudConfig,
    GPGConfig,
    InpaintConfig,
    TopDownConfig,
    dual_cloud_candidates,
    generate_topdown,
    grasp_nms,
    grasp_nms_reference,
    inpaint_depth,
    table_frame_from_plane,
)
from gtg_data.candidates.raycast import render_depth
from gtg_data.grasp import GraspArray


def random_grasps(rng, n, spread=0.08, n_clusters=3, scores_levels=5):
    a = np.zeros((n, 17), np.float32)
    a[:, 0] = rng.integers(0, scores_levels, n) / scores_levels
    a[:, 13:16] = rng.uniform(0, spread, (n, 3))
    base = Rotation.random(n_clusters, random_state=int(rng.integers(1 << 30))).as_matrix()
    R = base[rng.integers(0, n_clusters, n)] @ Rotation.from_rotvec(rng.normal(0, 0.3, (n, 3))).as_matrix()
    a[:, 4:13] = R.reshape(n, 9)
    return a


@pytest.mark.parametrize("seed", range(6))
def test_nms_matches_bruteforce(seed):
    rng = np.random.default_rng(seed)
    a = random_grasps(rng, int(rng.integers(50, 200)))
    # add near-threshold twins: translation just below / above 3 cm, rotation just below / above 30 deg
    base = a[:20].copy()
    for dt, dang in ((0.0299, 0.1), (0.0301, 0.1), (0.01, np.deg2rad(29.9)), (0.01, np.deg2rad(30.1))):
        twin = base.copy()
        twin[:, 13] += dt
        Rt = base[:, 4:13].reshape(-1, 3, 3) @ Rotation.from_rotvec([dang, 0, 0]).as_matrix()
        twin[:, 4:13] = Rt.reshape(-1, 9)
        a = np.concatenate([a, twin])
    ref = grasp_nms_reference(a, 0.03, np.deg2rad(30))
    for block in (7, 64, 4096):
        assert np.array_equal(grasp_nms(a, 0.03, np.deg2rad(30), block_size=block), ref)
    kept = grasp_nms(a, 0.005, np.deg2rad(1))
    assert np.array_equal(kept, grasp_nms_reference(a, 0.005, np.deg2rad(1)))


def test_nms_idempotent_sorted_and_stable():
    rng = np.random.default_rng(7)
    a = random_grasps(rng, 400, spread=0.05)
    kept = grasp_nms(GraspArray(a))
    scores = a[kept, 0]
    assert np.all(np.diff(scores) <= 0)  # sorted by score, descending
    again = grasp_nms(a[kept])
    assert np.array_equal(again, np.arange(len(kept)))
    # equal scores: stable, the earlier row survives
    b = np.repeat(a[:1], 3, axis=0)
    b[:, 0] = 0.0
    assert np.array_equal(grasp_nms(b), [0])


def test_nms_strict_thresholds():
    a = np.zeros((2, 17), np.float32)
    a[:, 4:13] = np.eye(3).ravel()
    a[1, 13] = 0.25  # exactly representable distance
    assert len(grasp_nms(a, 0.25, np.deg2rad(10))) == 2  # distance == threshold: not suppressed
    assert len(grasp_nms(a, 0.2500001, np.deg2rad(10))) == 1
    c = np.zeros((2, 17), np.float32)
    c[0, 4:13] = np.eye(3).ravel()
    c[1, 4:13] = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], float).ravel()  # exactly 90 deg about x
    assert len(grasp_nms(c, 0.03, np.pi / 2)) == 2  # angle == threshold: kept
    assert len(grasp_nms(c, 0.03, np.pi / 2 + 1e-6)) == 1
    # a 180-degree finger swap is not a duplicate
    d = c.copy()
    d[1, 4:13] = np.diag([1.0, -1.0, -1.0]).ravel()
    assert len(grasp_nms(d, 0.03, np.deg2rad(179))) == 2


def test_nms_bad_input():
    assert len(grasp_nms(np.zeros((0, 17), np.float32))) == 0
    with pytest.raises(ValueError, match="translation_thresh"):
        grasp_nms(np.zeros((1, 17)), -1.0)
    with pytest.raises(ValueError, match="shape"):
        grasp_nms(np.zeros((3, 4)))
    bad = np.zeros((2, 17))
    bad[0, 13] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        grasp_nms(bad)


def ramp_depth(h=60, w=80):
    v, u = np.mgrid[0:h, 0:w]
    return (0.5 + 0.0005 * u + 0.00025 * v).astype(np.float32)  # a tilted plane, ~0.5 mm/px


def test_inpaint_fills_workspace_holes_only():
    depth = ramp_depth()
    truth = depth.copy()
    holed = depth.copy()
    holed[20:30, 20:40] = 0.0  # inside the workspace
    holed[5:8, 70:75] = np.nan  # outside
    ws = np.zeros(depth.shape, bool)
    ws[:, :60] = True
    filled, mask = inpaint_depth(holed, ws)
    assert mask.sum() == 200 and mask[20:30, 20:40].all()
    assert np.abs(filled[20:30, 20:40] - truth[20:30, 20:40]).max() < 0.005  # NS on a plane: mm-level error (observed 3.7 mm)
    valid = holed > 0
    assert np.array_equal(filled[valid], holed[valid])  # valid depth unchanged
    assert (filled[5:8, 70:75] == 0).all() and not mask[5:8, 70:75].any()  # outside the workspace: untouched
    # downscaled variant still fills
    f2, m2 = inpaint_depth(holed, ws, InpaintConfig(downscale=2, radius=3))
    assert m2[20:30, 20:40].all() and np.abs(f2[20:30, 20:40] - truth[20:30, 20:40]).max() < 0.005


def test_inpaint_bad_inputs(caplog):
    with caplog.at_level(logging.WARNING):
        f, m = inpaint_depth(np.zeros((10, 10), np.float32))
    assert not m.any() and "no valid pixel" in caplog.text
    with pytest.raises(ValueError, match="workspace_mask shape"):
        inpaint_depth(ramp_depth(), np.ones((3, 3), bool))
    with pytest.raises(ValueError, match="radius"):
        InpaintConfig(radius=0)


K = np.array([[400.0, 0, 120], [0, 400.0, 90], [0, 0, 1]])


def small_scene_depth():
    table = trimesh.creation.box((0.3, 0.3, 0.02))
    table.apply_translation((0, 0, 0.51))
    box = trimesh.creation.box((0.04, 0.06, 0.06))
    box.apply_translation((0.02, 0.0, 0.47))
    cyl = trimesh.creation.cylinder(radius=0.025, height=0.08)
    cyl.apply_translation((-0.06, 0.03, 0.46))
    return render_depth([table, box, cyl], K, 180, 240)


def test_dual_cloud_merges_and_suppresses():
    depth = small_scene_depth()
    depth[60:75, 100:140] = 0.0  # a hole on the objects
    ws = np.zeros(depth.shape, bool)
    ws[20:160, 30:210] = True
    cfg = DualCloudConfig(gpg=GPGConfig(num_samples=60))
    cs = dual_cloud_candidates(depth, K, ws, config=cfg, seed=0)
    src = cs.provenance["source"]
    assert (src == 0).any() and (src == 1).any()
    assert np.all(np.diff(src.astype(int)) >= 0)  # raw first, then inpainted (stable unscored order)
    assert len(grasp_nms(cs.grasps, 0.005, np.deg2rad(1))) == len(cs)  # no near-duplicates left
    again = dual_cloud_candidates(depth, K, ws, config=cfg, seed=0)
    assert np.array_equal(again.grasps.array, cs.grasps.array)
    raw_only = dual_cloud_candidates(depth, K, ws, config=DualCloudConfig(gpg=GPGConfig(num_samples=60),
                                                                               use_inpainted=False))
    assert (raw_only.provenance["source"] == 0).all()


def test_dual_cloud_bad_inputs(caplog):
    with caplog.at_level(logging.WARNING):
        assert len(dual_cloud_candidates(np.zeros((20, 30), np.float32), K, None)) == 0
    assert "no valid pixel" in caplog.text
    with pytest.raises(ValueError, match="workspace_mask shape"):
        dual_cloud_candidates(np.ones((20, 30), np.float32), K, np.ones((30, 20), bool))
    with pytest.raises(ValueError, match="nms_translation"):
        DualCloudConfig(nms_translation=-0.1)


def table_transform():
    """Camera 0.5 m above the table looking straight down: table z up = -camera z."""
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[2, 3] = 0.5
    return T


def test_topdown_grid_yaw_width_approach():
    rng = np.random.default_rng(0)
    table = np.c_[rng.uniform(-0.1, 0.1, (2000, 2)), np.zeros(2000)]
    obj = np.c_[rng.uniform(0.0, 0.03, (500, 2)), rng.uniform(0.04, 0.05, 500)]  # a 5 cm tall block top
    T = table_transform()
    pts_cam = np.vstack([table, obj]) @ T[:3, :3].T - T[:3, :3].T @ T[:3, 3]  # table frame -> camera frame
    cfg = TopDownConfig()
    cs = generate_topdown(pts_cam, T, cfg)
    assert len(cs) > 0
    g = cs.grasps.transformed(T)  # back into the table frame
    assert g.validate().all()
    assert np.allclose(g.rotations[:, :, 0], [0, 0, -1], atol=1e-6)  # straight down
    xyz = g.translations.astype(np.float64)
    assert np.allclose(xyz / 0.01, np.round(xyz / 0.01), atol=1e-3)  # 1 cm grid
    assert np.allclose(g.widths, 0.10) and np.allclose(g.heights, 0.02)
    yaw = np.degrees(np.arctan2(g.rotations[:, 1, 1], g.rotations[:, 0, 1])) % 360
    assert set(np.round(yaw).astype(int) % 360) == {0, 30, 60, 90, 120, 150}
    # replicas down to z_min above the table; the table itself (below the margin) gives no seed
    assert xyz[:, 2].min() >= cfg.z_table + cfg.z_min - 1e-6
    assert xyz[:, 2].max() <= 0.05 + 1e-6
    levels = cs.provenance["level"]
    assert levels.max() >= 3 and (levels == 0).any()  # 0.04/0.05 -> 0.01 in 1 cm steps
    seed_z = np.round((xyz[:, 2] + 0.01 * levels) / 0.01).astype(int)
    assert set(seed_z) <= {4, 5}  # every replica hangs below an observed 4 cm or 5 cm cell
    # one candidate per (position, yaw)
    keys = np.round(np.c_[xyz, yaw] * 1000).astype(np.int64)
    assert len(np.unique(keys, axis=0)) == len(keys)
    assert np.all(cs.provenance["orientation_index"] < 6)
    cs12 = generate_topdown(pts_cam, T, TopDownConfig(yaw_range_deg=360))
    assert len(cs12) == 2 * len(cs)


def test_topdown_bad_inputs_and_plane(caplog):
    T = table_transform()
    with caplog.at_level(logging.WARNING):
        assert len(generate_topdown(np.zeros((0, 3)), T)) == 0
    with pytest.raises(ValueError, match="T_table_from_cloud"):
        generate_topdown(np.zeros((4, 3)), np.eye(3))
    with pytest.raises(ValueError, match="width"):
        TopDownConfig(width=-0.1)
    with pytest.raises(ValueError, match="yaw_range_deg"):
        TopDownConfig(yaw_range_deg=90)
    rng = np.random.default_rng(1)
    table = np.c_[rng.uniform(-0.1, 0.1, (3000, 2)), np.zeros(3000)]
    pts_cam = table @ T[:3, :3].T - T[:3, :3].T @ T[:3, 3]
    Te = table_frame_from_plane(pts_cam)
    z = pts_cam @ Te[:3, :3].T + Te[:3, 3]
    assert np.abs(z[:, 2]).max() < 1e-6  # plane at z = 0
    assert (Te[:3, :3] @ np.zeros(3) + Te[:3, 3])[2] > 0  # camera above the table
