"""Compiled kernels of the candidates stage == their references (seeded data and the real example frame).

voxel_downsample_mean vs its NumPy reference, the radius normals vs Open3D's estimate_normals (bit for
bit, including the distance-tie paths), the compiled hand search vs the NumPy search, and the whole
candidate set of the real frame with both.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from gtg_data.candidates import CloudConfig, GPGConfig, cloud_from_depth, generate_gpg, prepare_cloud
from gtg_data.candidates import cloud as cloud_mod
from gtg_data.candidates import gpg as gpg_mod
from gtg_data.candidates import normals as normals_mod
from gtg_data.candidates._hood import CellGrid
from gtg_data.candidates.cloud import estimate_normals_open3d, voxel_grid, voxel_grid_reference
from gtg_data.candidates.hand_search import RESULT_KEYS, search_hands
from gtg_data.candidates.normals import open3d_normals, radius_normals
from gtg_data.candidates.raycast import render_depth
from gtg_data.geometry import column_bounds, voxel_downsample_mean, voxel_downsample_mean_reference

K = np.array([[500.0, 0, 160], [0, 500.0, 120], [0, 0, 1]])
H, W = 240, 320


def _scene_depth(seed: int) -> np.ndarray:
    """A seeded table-top of a few primitives, ray cast (noise-free) from 55 cm above."""
    rng = np.random.default_rng(seed)
    table = trimesh.creation.box((0.3, 0.3, 0.02))
    table.apply_translation((0, 0, 0.56))
    meshes = [table]
    for i in range(3):
        m = (trimesh.creation.box(rng.uniform(0.03, 0.07, 3)) if i % 2 == 0
             else trimesh.creation.icosphere(subdivisions=2, radius=rng.uniform(0.02, 0.035)))
        m.apply_transform(trimesh.transformations.random_rotation_matrix(rng.random(3)))
        xy = rng.uniform(-0.08, 0.08, 2)
        m.apply_translation((xy[0], xy[1], 0.55 - m.bounds[1][2]))
        meshes.append(m)
    return render_depth(meshes, K, H, W)


def _voxel_cloud(seed: int, noise: float = 0.0) -> np.ndarray:
    pts = cloud_from_depth(_scene_depth(seed), K)
    if noise:
        pts = pts + np.random.default_rng(seed).normal(0, noise, pts.shape)
    return voxel_grid(pts, 0.003)


@pytest.mark.parametrize("dtype", [np.float64, np.float32, np.int64, np.int32])
def test_column_bounds_equals_numpy(dtype):
    """column_bounds (the grids' bounding pass) is numpy's min/max along axis 0, dtype kept."""
    rng = np.random.default_rng(3)
    for shape in [(1, 3), (5, 3), (4001, 3), (300, 2)]:
        a = (rng.normal(size=shape) * 50).astype(dtype)
        lo, hi = column_bounds(a)
        assert lo.dtype == a.dtype and hi.dtype == a.dtype
        np.testing.assert_array_equal(lo, a.min(axis=0))
        np.testing.assert_array_equal(hi, a.max(axis=0))
    if np.dtype(dtype).kind == "f":
        a = rng.normal(size=(100, 3)).astype(dtype)
        a[0, 0] = np.nan  # a NaN in the first row and one further down: that column is NaN, as in numpy
        a[57, 2] = np.nan
        lo, hi = column_bounds(a)
        np.testing.assert_array_equal(lo, a.min(axis=0))
        np.testing.assert_array_equal(hi, a.max(axis=0))
    with pytest.raises(ValueError, match="at least one row"):
        column_bounds(np.zeros((0, 3), dtype))


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_voxel_downsample_mean_equals_reference(dtype):
    rng = np.random.default_rng(3)
    clustered = np.repeat(rng.uniform(-0.3, 0.4, (400, 3)), rng.integers(1, 6, 400), axis=0)
    for pts in (rng.uniform(-0.5, 0.7, (5000, 3)), clustered, rng.normal(0.2, 0.05, (3000, 3)), np.ones((1, 3))):
        pts = pts.astype(dtype)
        for voxel in (0.003, 0.008, 0.05):
            got, ref = voxel_downsample_mean(pts, voxel), voxel_downsample_mean_reference(pts, voxel)
            assert got.dtype == ref.dtype and got.shape == ref.shape
            assert got.tobytes() == ref.tobytes()  # same voxels, same order, same bits
    assert voxel_downsample_mean(np.zeros((0, 3)), 0.01).shape == (0, 3)


def test_voxel_downsample_mean_real_frame(graspnet_example_dir):
    from gtg_data.graspnet import load_frame_dir

    pts = np.asarray(load_frame_dir(graspnet_example_dir).point_cloud(mask="workspace").points, np.float32)
    got, ref = voxel_downsample_mean(pts, 0.003), voxel_downsample_mean_reference(pts, 0.003)
    assert len(got) > 10000 and got.tobytes() == ref.tobytes()


@pytest.mark.parametrize("output", ["centroid", "corner"])
def test_voxel_grid_equals_reference(output):
    rng = np.random.default_rng(4)
    clustered = np.repeat(rng.uniform(-0.3, 0.4, (300, 3)), rng.integers(1, 6, 300), axis=0)
    for pts in (rng.uniform(-0.5, 0.7, (4000, 3)), clustered, cloud_from_depth(_scene_depth(4), K), np.ones((1, 3))):
        for cell in (0.003, 0.02):
            got, ref = voxel_grid(pts, cell, output), voxel_grid_reference(pts, cell, output)
            assert got.shape == ref.shape and got.tobytes() == ref.tobytes()  # same voxels, order and bits
    assert voxel_grid(np.zeros((0, 3)), 0.003).shape == (0, 3)


def test_radius_normals_grid_sizes(monkeypatch):
    """Large extents search a sparse key list instead of the dense prefix table; the normals do not change."""
    noisy = _voxel_cloud(5, noise=0.0004)
    far = np.concatenate([noisy, noisy[::3] + [1.5, -0.7, 0.9], [[40.0, 3.0, -2.0]]])  # far apart: sparse
    for pts in (noisy, far):
        ref = open3d_normals(pts, 0.03)
        assert radius_normals(pts, 0.03)[0].tobytes() == ref.tobytes()
        for max_cells in (8000, 0):
            monkeypatch.setattr(normals_mod, "MAX_GRID_CELLS", max_cells)
            assert len(normals_mod.normals_grid(pts, 0.03)[3]) > 0  # the sparse key list
            got, counts = radius_normals(pts, 0.03)
            assert got.tobytes() == ref.tobytes()
        monkeypatch.undo()
    # the counts follow sqrt(d2) <= radius exactly, at the sphere's boundary too
    line = np.array([[0.0, 0, 0], [0.03, 0, 0], [0.06, 0, 0], [0.0, 0.0299999, 0]])
    assert radius_normals(line, 0.03)[1].tolist() == [3, 3, 2, 2]


def test_radius_normals_equal_open3d(monkeypatch):
    from scipy.spatial import cKDTree

    noisy = _voxel_cloud(0, noise=0.0005)  # no distance ties: the compiled pass alone
    exact = _voxel_cloud(1)  # noise-free planes: distance ties at most points
    for pts in (noisy, exact):
        got, counts = radius_normals(pts, 0.03)
        assert got.tobytes() == open3d_normals(pts, 0.03).tobytes()
        kth, _ = cKDTree(pts).query(pts, k=[3])
        np.testing.assert_array_equal(counts >= 3, kth[:, 0] <= 0.03)
    # above, the tied points (most of `exact`) took Open3D's whole-cloud pass; here, one KD-tree query each
    monkeypatch.setattr(normals_mod, "TIE_LIST_MAX", 10**9)
    assert radius_normals(exact, 0.03)[0].tobytes() == open3d_normals(exact, 0.03).tobytes()
    # isolated points: identity covariance -> (0, 0, 1), counted as too few neighbours
    lone = np.array([[0.0, 0, 0], [1.0, 0, 0], [1.001, 0, 0]])
    n, c = radius_normals(lone, 0.03)
    assert n.tobytes() == open3d_normals(lone, 0.03).tobytes() and c.tolist() == [1, 2, 2]
    with pytest.raises(ValueError, match="radius"):
        radius_normals(lone, 0.0)


def test_radius_normals_reuse_equals_fresh():
    """The normals of a similar cloud (points added and removed, as inpainting does) reuse the previous ones
    only where exact: the result is the fresh estimate (and Open3D's) bit for bit."""
    from gtg_data.candidates.normals import radius_normals_of

    base = _voxel_cloud(6, noise=0.0004)
    rng = np.random.default_rng(6)
    prev = radius_normals_of(base, 0.03)
    assert prev.reusable.mean() > 0.9
    kept = base[rng.random(len(base)) > 0.02]  # removed points
    hole = kept[np.linalg.norm(kept[:, :2] - kept[0, :2], axis=1) > 0.02]  # a hole, then filled differently
    filled = np.concatenate([hole, kept[0] + rng.normal(0, 0.006, (40, 3))])
    for pts in (base, kept, filled[rng.permutation(len(filled))]):
        got = radius_normals_of(pts, 0.03, previous=prev)
        fresh = radius_normals_of(pts, 0.03)
        assert got.normals.tobytes() == fresh.normals.tobytes() == open3d_normals(pts, 0.03).tobytes()
        np.testing.assert_array_equal(got.counts, fresh.counts)
    # repeated points: nothing is reused (a multiset), still exact
    dup = np.concatenate([base, base[:50]])
    assert radius_normals_of(dup, 0.03, previous=prev).normals.tobytes() == open3d_normals(dup, 0.03).tobytes()
    # another radius: not reused
    assert radius_normals_of(base, 0.02, previous=prev).normals.tobytes() == open3d_normals(base, 0.02).tobytes()


def test_prepare_cloud_like_equals_fresh(graspnet_example_dir, monkeypatch):
    """The inpainted cloud of the real frame prepared with the raw one's normals == prepared alone, and most
    of its points are not estimated again."""
    from gtg_data.candidates.inpaint import inpaint_depth
    from gtg_data.graspnet import load_frame_dir

    fr = load_frame_dir(graspnet_example_dir)
    raw = prepare_cloud(cloud_from_depth(fr.depth, fr.intrinsics, fr.workspace_mask))
    filled, _ = inpaint_depth(fr.depth, fr.workspace_mask)
    pts = cloud_from_depth(filled, fr.intrinsics, fr.workspace_mask)
    estimated = []
    kernel = normals_mod._normals_kernel

    def counting(spts, sel, *args):
        estimated.append(len(sel))
        return kernel(spts, sel, *args)

    monkeypatch.setattr(normals_mod, "_normals_kernel", counting)
    got = prepare_cloud(pts, like=raw)
    monkeypatch.undo()
    fresh = prepare_cloud(pts)
    assert got.points.tobytes() == fresh.points.tobytes() and got.normals.tobytes() == fresh.normals.tobytes()
    assert max(estimated) < 0.6 * len(got.estimate.points)


def test_estimate_normals_equal_open3d_path():
    pts = _voxel_cloud(2, noise=0.0003)
    cam = np.zeros(3)
    (n1, ok1), (n2, ok2) = cloud_mod.estimate_normals(pts, 0.03, cam), estimate_normals_open3d(pts, 0.03, cam)
    np.testing.assert_array_equal(ok1, ok2)
    assert n1.tobytes() == n2.tobytes()


def test_ball_lists_equal_kdtree():
    from scipy.spatial import cKDTree

    from gtg_data.candidates.ball import ball_lists
    from gtg_data.candidates.gpg import _flatten

    pts = _voxel_cloud(3, noise=0.0002)
    rng = np.random.default_rng(5)
    queries = np.concatenate([pts[rng.choice(len(pts), 200, replace=False)],
                              rng.uniform(-0.3, 0.8, (50, 3))])  # also queries off the cloud
    tree = cKDTree(pts)
    for radius in (0.01, 0.03, 0.11):
        flat, ptr = ball_lists(pts, queries, radius)
        ref_flat, ref_ptr = _flatten(tree.query_ball_point(queries, radius))
        np.testing.assert_array_equal(ptr, ref_ptr)
        np.testing.assert_array_equal(flat, ref_flat)
    # a point exactly on the sphere counts (<=), as in the KD-tree
    on = np.array([[0.0, 0, 0], [0.5, 0, 0]])
    assert ball_lists(on, on[:1], 0.5)[1].tolist() == [0, 2]


@pytest.mark.parametrize("cfg", [
    GPGConfig(),
    GPGConfig(num_finger_placements=20),  # touching/overlapping fingers: the per-finger test
    GPGConfig(quirk_surface_lateral=True, quirk_duplicate_first_neighbor=True),
], ids=["default", "20-placements", "quirks"])
def test_hand_search_equals_numpy_reference(cfg):
    from scipy.spatial import cKDTree

    cloud = prepare_cloud(cloud_from_depth(_scene_depth(4), K))
    tree = cKDTree(cloud.points)
    samples = np.random.default_rng(0).choice(len(cloud), 300, replace=False)
    normal, binormal, axis, ok = gpg_mod.local_frames(cloud, samples, cfg)
    samples, normal, binormal, axis = samples[ok], normal[ok], binormal[ok], axis[ok]
    grid = CellGrid(cloud.points, cloud.normals, cfg.hood_cell)
    n_all = tree.query_ball_point(cloud.points[samples], cfg.hand_radius, return_length=True)
    got = search_hands(grid, samples, normal, binormal, axis, n_all, cfg)
    ref = gpg_mod.search_hands_reference(grid, samples, normal, binormal, axis, n_all, cfg)
    valid = ref["valid"]
    assert valid.sum() > 100
    np.testing.assert_array_equal(got["valid"], valid)
    for key in RESULT_KEYS:  # invalid hypotheses carry no result
        np.testing.assert_array_equal(got[key][valid], ref[key][valid], err_msg=key)


def test_candidates_identical_on_real_frame(graspnet_example_dir, monkeypatch):
    """prepare_cloud + GPG on the real frame: kernels vs Open3D normals and the NumPy search."""
    from gtg_data.graspnet import load_frame_dir

    frame = load_frame_dir(graspnet_example_dir)
    cfg = CloudConfig()
    pts = cloud_from_depth(frame.depth, frame.intrinsics, frame.workspace_mask)
    gcfg = GPGConfig(num_samples=400)
    fast = generate_gpg(prepare_cloud(pts, cfg), gcfg, seed=7)
    monkeypatch.setattr(cloud_mod, "estimate_normals", estimate_normals_open3d)
    monkeypatch.setattr(gpg_mod, "search_hands", gpg_mod.search_hands_reference)
    ref_cloud = prepare_cloud(pts, cfg)
    ref = generate_gpg(ref_cloud, gcfg, seed=7)
    assert len(fast) == len(ref) > 100
    assert fast.grasps.array.tobytes() == ref.grasps.array.tobytes()
    for key in ref.provenance:
        np.testing.assert_array_equal(fast.provenance[key], ref.provenance[key], err_msg=key)
