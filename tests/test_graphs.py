"""Candidate graph construction: region membership, FPS, kNN, features, batched == per-candidate reference."""

from __future__ import annotations

import numpy as np
import pytest

from gtg_data.graphs import (
    CSRGraphs,
    GraphConfig,
    build_graph_single,
    build_graphs,
    build_graphs_reference,
    densify,
)
from gtg_data.graphs.sampling import fps_padded, knn_padded
from gtg_data.grasp import GraspArray
from gtg_data.testing.scenes import random_rotations


def _identity_grasp(width=0.08, depth=0.02, height=0.02):
    return GraspArray.from_components(np.eye(3)[None], np.zeros((1, 3)), widths=width, depths=depth, heights=height)


def test_region_membership_at_box_edges():
    cfg = GraphConfig()
    eps = 1e-4
    # identity grasp at the origin: gripper frame == camera frame. inside x in (-0.04, 0.02), |y|<0.04, |z|<0.01
    pts = np.array([
        [0.0, 0.0, 0.0],                 # centre: inside
        [0.02 - eps, 0.04 - eps, 0.01 - eps],  # just inside the corner
        [0.02 + eps, 0.0, 0.0],          # just past the fingertips: outside region
        [-0.04 - eps, 0.0, 0.0],         # just behind the finger base: outside region
        [0.0, 0.04 + eps, 0.0],          # just beyond the jaw: outside region
        [0.0, 0.0, 0.01 + eps],          # just above the slab: outside region
        [0.0, 0.04 + 0.01 + 0.02 - eps, 0.0],  # last bit of the outside box along y
        [0.0, 0.04 + 0.01 + 0.02 + eps, 0.0],  # beyond the outside box: dropped
        [0.02 + 0.02 + eps, 0.0, 0.0],   # beyond front margin: dropped
        [-0.04 - 0.02 + eps, 0.0, 0.0],  # inside back margin: outside region
        [0.0, 0.0, 0.01 + 0.02 + eps],   # beyond z margin: dropped
    ], np.float32)
    g = build_graphs(pts, _identity_grasp(), config=cfg)
    assert g.num_graphs == 1 and g.n_inside[0] == 2
    view = g.graph(0)
    inside = {tuple(np.round(p, 5)) for p in view.xyz[view.region == 0]}
    outside = {tuple(np.round(p, 5)) for p in view.xyz[view.region == 1]}
    assert inside == {tuple(np.round(pts[i], 5)) for i in (0, 1)}
    assert outside == {tuple(np.round(pts[i], 5)) for i in (2, 3, 4, 5, 6, 9)}


def test_points_move_into_the_gripper_frame():
    rng = np.random.default_rng(3)
    R = random_rotations(rng, 1)[0]
    t = np.array([0.1, -0.2, 0.6])
    local = np.array([[0.0, 0.01, 0.0], [0.01, -0.02, 0.005]])  # inside the closing region
    pts = (local @ R.T + t).astype(np.float32)
    g = build_graphs(pts, GraspArray.from_components(R[None], t[None], widths=0.08), config=GraphConfig())
    np.testing.assert_allclose(np.sort(g.node_xyz, axis=0), np.sort(local, axis=0), atol=1e-6)
    assert (g.node_region == 0).all()


def test_fps_counts_and_spread():
    rng = np.random.default_rng(0)
    cfg = GraphConfig()
    pts = rng.uniform([-0.04, -0.04, -0.01], [0.02, 0.04, 0.01], (3000, 3)).astype(np.float32)
    g = build_graphs(pts, _identity_grasp(), config=cfg)
    assert g.n_inside[0] == 70 and g.num_nodes[0] == 70  # all points inside: only the inside set
    xyz = g.graph(0).xyz
    assert len(np.unique(xyz, axis=0)) == 70
    d = np.linalg.norm(xyz[:, None] - xyz[None], axis=-1) + np.eye(70)
    rand = pts[rng.choice(len(pts), 70, replace=False)]
    dr = np.linalg.norm(rand[:, None] - rand[None], axis=-1) + np.eye(70)
    assert d.min() > 2 * dr.min()  # FPS picks are spread out


def test_fps_small_sets_keep_all_points_and_duplicates():
    xyz = np.array([[[0.0, 0, 0], [0.0, 0, 0], [1.0, 0, 0], [9.0, 9, 9]]], np.float32)
    valid = np.array([[True, True, True, False]])
    sel, keep = fps_padded(xyz, valid, 5)
    assert keep[0].tolist() == [True, True, True, False, False]
    assert sorted(sel[0, :3].tolist()) == [0, 1, 2]  # each point once, padding never picked


def test_knn_true_nearest_and_small_graph_fill():
    rng = np.random.default_rng(1)
    xyz = rng.normal(size=(2, 140, 3)).astype(np.float32)
    num = np.array([140, 3])
    nbr = knn_padded(xyz, num, 5)
    d = np.linalg.norm(xyz[0][:, None] - xyz[0][None], axis=-1)
    np.fill_diagonal(d, np.inf)
    np.testing.assert_array_equal(nbr[0], np.argsort(d, axis=1)[:, :5])
    assert not (nbr[0] == np.arange(140)[:, None]).any()  # no self loops
    # 3 nodes: 2 real neighbours, the rest repeat the nearest; padding slots point to themselves
    d1 = np.linalg.norm(xyz[1, :3][:, None] - xyz[1, :3][None], axis=-1)
    np.fill_diagonal(d1, np.inf)
    nearest = np.argsort(d1, axis=1)
    np.testing.assert_array_equal(nbr[1, :3, :2], nearest[:, :2])
    np.testing.assert_array_equal(nbr[1, :3, 2:], np.repeat(nearest[:, :1], 3, axis=1))
    np.testing.assert_array_equal(nbr[1, 3:], np.repeat(np.arange(3, 140)[:, None], 5, axis=1))
    lone = knn_padded(np.zeros((1, 4, 3), np.float32), np.array([1]), 5)
    assert (lone[0, 0] == 0).all()


def _scene(rng, n_points=8000, n_grasps=60):
    pts = rng.uniform([-0.15, -0.15, 0.5], [0.15, 0.15, 0.65], (n_points, 3)).astype(np.float32)
    R = random_rotations(rng, n_grasps)
    t = pts[rng.integers(0, n_points, n_grasps)]
    grasps = GraspArray.from_components(R, t, widths=rng.uniform(0.01, 0.1, n_grasps),
                                        depths=rng.choice([0.01, 0.02, 0.04], n_grasps), heights=0.02)
    return pts, grasps


def test_batched_equals_single_reference():
    rng = np.random.default_rng(7)
    pts, grasps = _scene(rng, 20000, 60)
    cfg = GraphConfig(batch_size=7, crop_chunk=25, max_batch_points=3000)  # force many sub-batches
    batched = build_graphs(pts, grasps, config=cfg)
    ref = build_graphs_reference(pts, grasps, config=cfg)
    assert batched.num_graphs == len(grasps)
    for f in ("node_xyz", "node_region", "nbr", "node_ptr", "n_inside"):
        np.testing.assert_array_equal(getattr(batched, f), getattr(ref, f), err_msg=f)
    assert (batched.n_inside == 70).any() and (batched.n_inside < 70).any()  # both saturated and short sets
    assert (batched.num_nodes > 0).all()
    one = build_graph_single(pts, grasps.array[5], config=cfg)
    assert one.equals(batched.take([5]))


def test_graph_invariants_and_features():
    rng = np.random.default_rng(11)
    pts, grasps = _scene(rng, 4000, 40)
    g = build_graphs(pts, grasps)
    for i in range(g.num_graphs):
        v = g.graph(i)
        n = v.num_nodes
        assert (v.region[: v.n_inside] == 0).all() and (v.region[v.n_inside:] == 1).all()
        assert v.n_inside <= 70 and n - v.n_inside <= 70
        if n > 5:
            assert (v.nbr < n).all() and not (v.nbr == np.arange(n)[:, None]).any()
            assert all(len(set(row)) == 5 for row in v.nbr.tolist())
        f = v.features()
        np.testing.assert_array_equal(f[:, 3], v.region == 0)
        np.testing.assert_array_equal(f[:, 3] + f[:, 4], np.ones(n))


def test_empty_inputs_and_bad_input():
    cfg = GraphConfig()
    g = build_graphs(np.zeros((0, 3), np.float32), _identity_grasp(), config=cfg)
    assert g.num_graphs == 1 and g.num_nodes[0] == 0
    assert build_graphs(np.ones((5, 3)), GraspArray.empty(), config=cfg).num_graphs == 0
    with pytest.raises(ValueError, match="points"):
        build_graphs(np.ones((5, 2)), _identity_grasp(), config=cfg)
    bad = _identity_grasp().array.copy()
    bad[0, 4] = 3.0
    with pytest.raises(ValueError, match="row 0"):
        build_graphs(np.ones((5, 3)), GraspArray(bad), config=cfg)
    with pytest.raises(ValueError, match="max_inside"):
        GraphConfig(max_inside=200, max_outside=100)


def test_csr_take_concat_and_dense():
    rng = np.random.default_rng(5)
    pts, grasps = _scene(rng, 3000, 12)
    g = build_graphs(pts, grasps)
    sub = g.take([3, 0, 7])
    assert sub.graph(1).xyz.tobytes() == g.graph(0).xyz.tobytes()
    both = CSRGraphs.concat([g.take(slice(0, 5)), g.take(slice(5, 12))])
    assert both.equals(g)
    dense = densify(g, max_nodes=140)
    n = g.num_nodes
    assert dense["x"].shape == (12, 140, 5) and dense["nbr"].dtype == np.int64
    np.testing.assert_array_equal(dense["mask"].sum(1), n)
    i = int(np.argmin(n))
    np.testing.assert_array_equal(dense["x"][i, : n[i]], g.graph(i).features())
    assert (dense["x"][i, n[i]:] == 0).all()
    np.testing.assert_array_equal(dense["nbr"][i, n[i]:, 0], np.arange(n[i], 140))
    with pytest.raises(ValueError, match="max_nodes"):
        densify(g, max_nodes=10)


def test_real_frame_batched_equals_reference(graspnet_example_dir):
    """On the real GraspNet frame (shared/, skipped when absent): batched == reference, boxes respected."""
    from gtg_data.geometry import voxel_downsample_mean
    from gtg_data.graspnet import load_frame_dir

    frame = load_frame_dir(graspnet_example_dir)
    pts = voxel_downsample_mean(frame.point_cloud(mask="workspace").points, 0.005).astype(np.float32)
    rng = np.random.default_rng(2)
    n = 24
    t = pts[rng.integers(0, len(pts), n)]
    grasps = GraspArray.from_components(random_rotations(rng, n), t, widths=0.1, depths=0.02, heights=0.02)
    cfg = GraphConfig(batch_size=5)
    batched = build_graphs(pts, grasps, config=cfg)
    assert batched.equals(build_graphs_reference(pts, grasps, config=cfg))
    assert (batched.num_nodes > 0).all()
    inside = batched.node_xyz[batched.node_region == 0]
    assert (inside[:, 0] > -0.04).all() and (inside[:, 0] < 0.02).all()
    assert (np.abs(inside[:, 1]) < 0.05).all() and (np.abs(inside[:, 2]) < 0.01).all()


@pytest.mark.parametrize("cell,slots,threads", [(0.004, 1, 1), (0.01, 3, 2), (0.05, 40, 3)])
def test_batched_equals_reference_for_any_grid_and_threads(cell, slots, threads):
    """The crop grid, its row width and the thread count only change speed: output == reference."""
    rng = np.random.default_rng(13)
    pts, grasps = _scene(rng, 6000, 30)
    cfg = GraphConfig(crop_cell=cell, crop_slots=slots, threads=threads, crop_chunk=8, knn_batch=3,
                      max_batch_points=500)
    assert build_graphs(pts, grasps, config=cfg).equals(build_graphs_reference(pts, grasps, config=cfg))


def test_ties_and_duplicates_match_reference():
    """A lattice cloud with every point twice: FPS and kNN meet exact distance ties everywhere."""
    g = np.arange(-0.05, 0.0501, 0.01)
    lattice = np.stack(np.meshgrid(g, g, np.arange(-0.02, 0.0201, 0.01), indexing="ij"), -1).reshape(-1, 3)
    pts = np.concatenate([lattice, lattice[::-1]]).astype(np.float32)
    rng = np.random.default_rng(4)
    n = 12
    R = np.concatenate([np.eye(3)[None], random_rotations(rng, n - 1)])
    grasps = GraspArray.from_components(R, rng.uniform(-0.01, 0.01, (n, 3)) * (np.arange(n) > 0)[:, None],
                                        widths=0.06, depths=0.02, heights=0.02)
    cfg = GraphConfig(max_batch_points=2000)
    batched = build_graphs(pts, grasps, config=cfg)
    assert batched.equals(build_graphs_reference(pts, grasps, config=cfg))
    v = batched.graph(0)  # axis-aligned grasp: 25 lattice points inside, each twice; all 50 kept
    assert v.n_inside == 50 and len(np.unique(v.xyz[: v.n_inside], axis=0)) == 25
    assert len(np.unique(v.xyz[:25], axis=0)) == 25  # FPS takes every distinct point before any duplicate


def test_knn_ties_resolve_to_lower_index():
    xyz = np.zeros((1, 8, 3), np.float32)
    xyz[0, :, 0] = [0, 1, -1, 1, -1, 2, -2, 2]  # node 0 has equal-distance pairs (1, 2), (3, 4), (5, 6, 7)
    nbr = knn_padded(xyz, np.array([8]), 5)
    assert nbr[0, 0].tolist() == [1, 2, 3, 4, 5]
    d = np.abs(xyz[0, :, 0][:, None] - xyz[0, :, 0][None])
    np.fill_diagonal(d, np.inf)
    np.testing.assert_array_equal(nbr[0], np.argsort(d, axis=1, kind="stable")[:, :5])


def test_far_from_origin_scene_matches_reference():
    """Cloud and grasps 50 m away: the crop's rounding slack scales with the coordinates."""
    rng = np.random.default_rng(21)
    pts, grasps = _scene(rng, 5000, 16)
    shift = np.array([50.0, -30.0, 20.0])
    pts = (pts + shift).astype(np.float32)
    moved = GraspArray.from_components(grasps.rotations, grasps.translations + shift, widths=grasps.widths,
                                       depths=grasps.depths, heights=grasps.heights)
    cfg = GraphConfig()
    batched = build_graphs(pts, moved, config=cfg)
    assert batched.equals(build_graphs_reference(pts, moved, config=cfg)) and (batched.num_nodes > 0).all()
