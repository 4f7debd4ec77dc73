"""Tests of gtg_data.candidates: cloud preparation, GPG, CandidateSet (synthetic primitives, seeded)."""

from __future__ import annotations

import logging

import numpy as np
import pytest
import trimesh

from gtg_data.candidates import (
    CandidateSet,
    CloudConfig,
    GPGConfig,
    PreparedCloud,
    cloud_from_depth,
    generate_gpg,
    prepare_cloud,
)
from gtg_data.candidates.cloud import remove_statistical_outliers, voxel_grid
from gtg_data.candidates.gpg import hand_frames
from gtg_data.candidates.raycast import render_depth
from gtg_data.grasp import GraspArray

K = np.array([[500.0, 0, 160], [0, 500.0, 120], [0, 0, 1]])
H, W = 240, 320
Z_TABLE = 0.55  # camera looks straight down at the table from 55 cm


def table_mesh(size=0.24):
    t = trimesh.creation.box((size, size, 0.02))
    t.apply_translation((0, 0, Z_TABLE + 0.01))
    return t


def render_cloud(meshes, config=CloudConfig()):
    depth = render_depth(meshes, K, H, W)
    return prepare_cloud(cloud_from_depth(depth, K), config)


def gripper_check(cs: CandidateSet, cloud: PreparedCloud, cfg: GPGConfig, tol=1e-5):
    """Per candidate: (points in fingers, points behind the base, points in the closing region) with GPG's hand."""
    g = cs.grasps
    R = g.rotations.astype(np.float64)
    t = g.translations.astype(np.float64)
    d = g.depths.astype(np.float64)
    samples = cloud.points[cs.provenance["sample_index"]]
    half_gap = cfg.gap / 2
    out = []
    for i in range(len(g)):
        near = np.linalg.norm(cloud.points - samples[i], axis=1) <= cfg.hand_radius
        q = (cloud.points[near] - t[i]) @ R[i]
        slab = np.abs(q[:, 2]) < cfg.hand_height - tol
        x_in = (q[:, 0] > d[i] - cfg.hand_depth + tol) & (q[:, 0] < d[i] - tol)
        y = np.abs(q[:, 1])
        fingers = slab & x_in & (y > half_gap + tol) & (y < half_gap + cfg.finger_width - tol)
        behind = slab & (q[:, 0] < d[i] - cfg.hand_depth - tol)
        closing = slab & x_in & (y < half_gap - tol)
        out.append((fingers.sum(), behind.sum(), closing.sum()))
    return np.array(out)


@pytest.fixture(scope="module")
def box_scene():
    box = trimesh.creation.box((0.05, 0.07, 0.08))
    yaw = trimesh.transformations.rotation_matrix(np.deg2rad(30), [0, 0, 1])
    box.apply_transform(yaw)
    centre = np.array([0.04, 0.02, Z_TABLE - 0.04])
    box.apply_translation(centre)
    return [table_mesh(), box], yaw[:3, :3], centre


def test_gpg_box_rotations_and_hand_model(box_scene):
    meshes, _, _ = box_scene
    cloud = render_cloud(meshes)
    cfg = GPGConfig(num_samples=60)
    cs = generate_gpg(cloud, cfg, seed=3)
    assert len(cs) > 50
    assert cs.grasps.validate().all()
    R = cs.grasps.rotations.astype(np.float64)
    assert np.allclose(R @ R.transpose(0, 2, 1), np.eye(3), atol=1e-5)
    assert np.allclose(np.linalg.det(R), 1.0, atol=1e-5)
    counts = gripper_check(cs, cloud, cfg)
    assert (counts[:, 0] == 0).all(), "a cloud point lies inside a finger"
    assert (counts[:, 1] == 0).all(), "a cloud point lies behind the hand base"
    assert (counts[:, 2] >= 1).all(), "empty closing region"
    # GraspNet columns
    g = cs.grasps
    assert np.allclose(g.widths, cfg.gap) and np.allclose(g.heights, 0.02) and np.allclose(g.depths, 0.04)
    assert (g.scores == 0).all() and (g.object_ids == -1).all()
    # provenance
    p = cs.provenance
    assert set(np.unique(p["orientation_index"])) <= set(range(8))
    assert np.abs(p["top"][:, None] - cfg.deepen_tops()[None]).min(axis=1).max() < 1e-6
    assert (p["source"] == 0).all()
    assert np.all(p["object_width"] >= 0) and np.all(p["object_width"] <= cfg.gap + 1e-6)
    # deepenHand pushes the hand well beyond the initial bite for most candidates
    assert np.mean(p["top"] > cfg.init_bite + 1e-9) > 0.5


def test_gpg_box_half_antipodal_close_along_face_normals(box_scene):
    """With exact face normals, every half-antipodal candidate closes along a box face normal (5 deg cone)."""
    meshes, yaw, centre = box_scene
    depth, normals = render_depth(meshes, K, H, W, return_normals=True)
    valid = depth > 0
    keep = np.random.default_rng(5).random(int(valid.sum())) < 0.4  # thin the cloud: speed only
    pts = cloud_from_depth(depth, K)[keep]
    cloud = PreparedCloud(pts, normals[valid][keep])
    local = (pts - centre) @ yaw
    on_box = np.flatnonzero(np.all(np.abs(local) < np.array([0.025, 0.035, 0.04]) + 0.001, axis=1))
    rng = np.random.default_rng(0)
    cs = generate_gpg(cloud, GPGConfig(), sample_indices=rng.choice(on_box, 120, replace=False))
    half = cs.provenance["antipodal_half"]
    assert half.sum() >= 10
    closing = cs.grasps.rotations.astype(np.float64)[:, :, 1]
    cosines = np.abs(closing @ yaw).max(axis=1)  # columns of yaw = box axes = face normals
    assert np.all(cosines[half] > np.cos(np.deg2rad(5.0)) - 1e-6)
    assert not cs.provenance["antipodal_full"].any()  # a single view never sees two opposite faces


def test_gpg_cylinder_closes_perpendicular_to_axis():
    cyl = trimesh.creation.cylinder(radius=0.03, height=0.14)
    cyl.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))  # axis along camera x
    cyl.apply_translation((0.0, 0.0, Z_TABLE - 0.03))
    cloud = render_cloud([table_mesh(), cyl])
    p = cloud.points
    on_cyl = np.flatnonzero((np.hypot(p[:, 1], p[:, 2] - (Z_TABLE - 0.03)) < 0.031) & (np.abs(p[:, 0]) < 0.05)
                            & (p[:, 2] < Z_TABLE - 0.015))
    cs = generate_gpg(cloud, GPGConfig(), sample_indices=np.random.default_rng(1).choice(on_cyl, 60, replace=False))
    assert len(cs) > 100
    closing = cs.grasps.rotations.astype(np.float64)[:, :, 1]
    # tolerance 5 deg: curvature axis from 3 cm-radius normals of a 3 mm voxel grid (observed < 2 deg)
    assert np.degrees(np.arcsin(np.abs(closing[:, 0]))).max() < 5.0
    hand_axis = cs.grasps.rotations.astype(np.float64)[:, :, 2]
    assert np.abs(hand_axis[:, 0]).min() > np.cos(np.deg2rad(5.0))  # hand axis = -curvature axis = cylinder axis


def test_gpg_sphere_grasps_through_centre():
    centre = np.array([0.0, 0.01, Z_TABLE - 0.035])
    sph = trimesh.creation.icosphere(subdivisions=4, radius=0.035)
    sph.apply_translation(centre)
    cloud = render_cloud([table_mesh(), sph])
    r = cloud.points - centre
    dist = np.linalg.norm(r, axis=1)
    view = -np.einsum("ij,ij->i", r / dist[:, None], cloud.points / np.linalg.norm(cloud.points, axis=1)[:, None])
    good = np.flatnonzero((np.abs(dist - 0.035) < 0.002) & (view > 0.5))  # well-seen cap
    cs = generate_gpg(cloud, GPGConfig(), sample_indices=np.random.default_rng(2).choice(good, 60, replace=False))
    assert len(cs) > 100
    R = cs.grasps.rotations.astype(np.float64)
    q = np.einsum("nji,nj->ni", R, centre - cs.grasps.translations.astype(np.float64))
    # the hand's mid-plane contains the normal, hence the centre (tolerance: normal estimation on a 3.5 cm
    # sphere with a 3 cm radius, one-sided view; observed median ~2 mm, max ~6 mm)
    assert np.median(np.abs(q[:, 2])) < 0.003
    assert np.abs(q[:, 2]).max() < 0.008
    assert np.abs(q[:, 1]).max() < GPGConfig().gap / 2  # the centre lies between the fingers


def two_plates(gap=0.04, n=15, spacing=0.002):
    """Two parallel plates x-z at y = +-gap/2 with outward normals: both faces of a 4 cm thick slab object."""
    a = (np.arange(n) - (n - 1) / 2) * spacing
    xx, zz = np.meshgrid(a, a, indexing="ij")
    plate = np.stack([xx.ravel(), np.zeros(xx.size), zz.ravel()], axis=1)
    left = plate + [0, -gap / 2, 0]
    right = plate + [0, gap / 2, 0]
    pts = np.concatenate([left, right])
    nrm = np.concatenate([np.tile([0, -1.0, 0], (len(left), 1)), np.tile([0, 1.0, 0], (len(right), 1))])
    return PreparedCloud(pts, nrm)


def test_antipodal_full_on_facing_plates():
    cloud = two_plates()
    # sample a point on the left plate; its frame normal is -y, curvature axis in the plate plane
    centre_idx = int(np.argmin(np.linalg.norm(cloud.points - [0, -0.02, 0], axis=1)))
    cs = generate_gpg(cloud, GPGConfig(), sample_indices=[centre_idx])
    assert len(cs) >= 1
    closing = cs.grasps.rotations.astype(np.float64)[:, :, 1]
    along_y = np.abs(closing[:, 1]) > np.cos(np.deg2rad(5))
    assert along_y.any()
    # grasps closing along y see both plates as extremal, viable sides with >= 12 points each
    assert cs.provenance["antipodal_full"][along_y].all()
    assert cs.provenance["antipodal_half"][along_y].all()
    assert np.allclose(cs.provenance["object_width"][along_y], 0.04, atol=1e-6)
    # min_viable above the plate size makes them half only
    cs2 = generate_gpg(cloud, GPGConfig(min_viable=500), sample_indices=[centre_idx])
    assert not cs2.provenance["antipodal_full"].any() and cs2.provenance["antipodal_half"].any()
    # quirk 3 (duplicated first neighbour) can only raise the viable counts
    cs3 = generate_gpg(cloud, GPGConfig(quirk_duplicate_first_neighbor=True), sample_indices=[centre_idx])
    assert cs3.provenance["antipodal_full"].sum() >= cs.provenance["antipodal_full"].sum()


def test_hand_frames_match_gpg_formula():
    rng = np.random.default_rng(0)
    F, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    F[:, 2] = np.cross(F[:, 0], F[:, 1])
    angles = GPGConfig().angles
    assert np.allclose(np.degrees(angles), np.arange(-90, 90, 22.5))
    Hs = hand_frames(F[None, :, 0], F[None, :, 1], F[None, :, 2], angles)[0]
    for k, th in enumerate(angles):
        Rz = np.array([[np.cos(th), -np.sin(th), 0], [np.sin(th), np.cos(th), 0], [0, 0, 1]])
        assert np.allclose(Hs[k], F @ np.diag([-1, 1, -1]) @ Rz)
        assert np.isclose(np.linalg.det(Hs[k]), 1.0)


def test_translation_convention_and_width_modes(box_scene):
    meshes, _, _ = box_scene
    cloud = render_cloud(meshes)
    a = generate_gpg(cloud, GPGConfig(num_samples=20, graspnet_depth=0.02), seed=5)
    b = generate_gpg(cloud, GPGConfig(num_samples=20, graspnet_depth=0.04, width_mode="object"), seed=5)
    assert len(a) == len(b) > 0
    # t = top - depth * approach: changing depth by 2 cm moves t by 2 cm along -approach
    diff = b.grasps.translations - a.grasps.translations
    assert np.allclose(diff, -0.02 * a.grasps.approaches, atol=1e-6)
    assert np.allclose(b.grasps.widths, np.minimum(b.provenance["object_width"] + 0.01, 0.10), atol=1e-6)
    c = generate_gpg(cloud, GPGConfig(num_samples=20, width_mode="gpg_raw"), seed=5)
    assert np.allclose(c.grasps.widths, c.provenance["gpg_width_raw"])


def test_gpg_seeded_and_sample_count(box_scene):
    cloud = render_cloud(box_scene[0])
    a = generate_gpg(cloud, GPGConfig(num_samples=30), seed=11)
    b = generate_gpg(cloud, GPGConfig(num_samples=30), seed=11)
    assert np.array_equal(a.grasps.array, b.grasps.array)
    assert len(np.unique(a.provenance["sample_index"])) <= 30
    # chunking is a pure batching choice
    c = generate_gpg(cloud, GPGConfig(num_samples=30, chunk_samples=7), seed=11)
    assert np.array_equal(a.grasps.array, c.grasps.array)


def test_cloud_preparation():
    rng = np.random.default_rng(0)
    pts = rng.uniform([-0.1, -0.1, 0.5], [0.1, 0.1, 0.52], (5000, 3))
    corner = voxel_grid(pts, 0.003, "corner")
    origin = pts.min(axis=0)
    idx = (corner - origin) / 0.003
    assert np.allclose(idx, np.round(idx), atol=1e-6)  # lower corners of the grid
    centroid = voxel_grid(pts, 0.003, "centroid")
    assert len(centroid) == len(corner)
    assert np.abs(centroid - corner).max() <= 0.003 + 1e-12  # inside its voxel
    assert np.all(centroid - corner >= -1e-12)
    # normals point towards the camera at the origin
    c = prepare_cloud(pts)
    assert np.all(np.einsum("ij,ij->i", c.normals, c.points) < 0)
    assert np.allclose(np.linalg.norm(c.normals, axis=1), 1.0)
    # crop: strict box
    c2 = prepare_cloud(pts, CloudConfig(workspace_min=(0, -1, -1), workspace_max=(1, 1, 1)))
    assert c2.points[:, 0].min() > 0
    # outlier removal: off by default (GtG 2.0), removes a small far cluster when on
    far = np.array([0.0, 0.0, 0.7]) + rng.normal(0, 0.002, (6, 3))
    pts_out = np.vstack([pts, far])
    assert not remove_statistical_outliers(pts_out)[-6:].any()
    kept = prepare_cloud(pts_out, CloudConfig(voxelize=False))
    removed = prepare_cloud(pts_out, CloudConfig(voxelize=False, remove_outliers=True))
    assert (kept.points[:, 2] > 0.6).sum() == 6
    assert (removed.points[:, 2] > 0.6).sum() == 0


def test_quirk_options():
    cfg = CloudConfig(viewpoint_pose=tuple(np.array([[1, 0, 0, 0.1], [0, 1, 0.2, 0], [0, 0.3, 1, 0], [0, 0, 0, 1]],
                                                    float).ravel()))
    assert np.allclose(cfg.camera_position, [0.1, 0, 0])
    assert np.allclose(CloudConfig(viewpoint_pose=cfg.viewpoint_pose, quirk_viewpoint_elements=True).camera_position,
                       [0.1, 0.2, 0.3])
    cloud = two_plates()
    idx = int(np.argmin(np.linalg.norm(cloud.points - [0, -0.02, 0], axis=1)))
    fixed = generate_gpg(cloud, GPGConfig(), sample_indices=[idx])
    quirk = generate_gpg(cloud, GPGConfig(quirk_surface_lateral=True), sample_indices=[idx])
    assert np.allclose(fixed.grasps.array, quirk.grasps.array)
    assert not np.allclose(fixed.provenance["surface"], quirk.provenance["surface"])


def test_bad_inputs(caplog):
    with caplog.at_level(logging.WARNING):
        assert len(generate_gpg(prepare_cloud(np.zeros((0, 3))), GPGConfig())) == 0
    assert [r.getMessage() for r in caplog.records] == [
        "prepare_cloud: empty cloud",
        "generate_gpg: cloud has 0 points, fewer than min_frame_neighbors=3; no candidates"]
    caplog.clear()
    with caplog.at_level(logging.WARNING):
        assert len(generate_gpg(prepare_cloud(np.array([[0, 0, 0.5], [0, 0.001, 0.5]])), GPGConfig())) == 0
    assert caplog.records[0].getMessage() == "prepare_cloud: only 1 points left after crop/voxel grid; need >= 3 for normals"
    pts = np.random.default_rng(0).uniform([-0.05, -0.05, 0.5], [0.05, 0.05, 0.51], (500, 3))
    pts[::10] = np.nan
    c = prepare_cloud(pts)
    assert np.isfinite(c.points).all() and len(c) > 0
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        prepare_cloud(np.zeros((5, 2)))
    with pytest.raises(ValueError, match="finger_width"):
        GPGConfig(finger_width=-0.01)
    with pytest.raises(ValueError, match="num_orientations"):
        GPGConfig(num_orientations=0)
    with pytest.raises(ValueError, match="voxel_output"):
        CloudConfig(voxel_output="middle")
    with pytest.raises(ValueError, match="width_mode"):
        GPGConfig(width_mode="wide")
    with pytest.raises(ValueError, match="mask shape"):
        cloud_from_depth(np.ones((4, 5)), K, np.ones((5, 4), bool))
    with pytest.raises(ValueError, match="sample_indices"):
        generate_gpg(two_plates(), GPGConfig(), sample_indices=[10**6])
    with pytest.raises(ValueError, match="PreparedCloud"):
        generate_gpg(np.zeros((10, 3)), GPGConfig())


def test_candidate_set_ops():
    cloud = two_plates()
    cs = generate_gpg(cloud, GPGConfig(num_samples=20), seed=0)
    assert len(cs) > 2
    sub = cs.take([1, 0])
    assert np.array_equal(sub.grasps.array[0], cs.grasps.array[1])
    both = CandidateSet.concat([cs, sub])
    assert len(both) == len(cs) + 2
    table = both.to_arrow()
    assert table.num_rows == len(both)
    assert {"sample_index", "orientation_index", "source", "antipodal_half", "antipodal_full", "gpg_width_raw",
            "object_width", "score", "tx"} <= set(table.column_names)
    assert str(table.schema.field("sample_index").type) == "int32"
    assert len(cs.take(np.zeros(len(cs), bool))) == 0
    with pytest.raises(ValueError, match="provenance"):
        CandidateSet(GraspArray.empty(), {})
    with pytest.raises(ValueError, match="concat"):
        CandidateSet.concat([cs, CandidateSet.empty()])
