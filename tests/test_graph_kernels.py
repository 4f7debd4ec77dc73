"""The graph stage's compiled kernels equal their NumPy references bit for bit (seeded data, ties included)."""

from __future__ import annotations

import numpy as np
import pytest

from gtg_data.graphs import GraphConfig, build_graphs
from gtg_data.graphs.build import _assemble, _fps_region
from gtg_data.graphs.kernels import (
    assemble_kernel,
    crop_kernel,
    fps_groups_kernel,
    fps_regions_kernel,
    knn_dense_kernel,
)
from gtg_data.graphs.regions import PointIndex, crop_regions, crop_regions_reference
from gtg_data.graphs.sampling import knn_planes
from gtg_data.grasp import GraspArray
from gtg_data.testing.scenes import random_rotations


def _scene(seed, n_points=6000, n_grasps=40, lattice=False):
    rng = np.random.default_rng(seed)
    if lattice:  # every point twice on a 1 cm lattice: exact distance ties everywhere
        g = np.arange(-0.06, 0.0601, 0.01)
        pts = np.stack(np.meshgrid(g, g, np.arange(-0.03, 0.0301, 0.01), indexing="ij"), -1).reshape(-1, 3)
        pts = np.concatenate([pts, pts[::-1]]).astype(np.float32)
        t = rng.uniform(-0.01, 0.01, (n_grasps, 3)) * (np.arange(n_grasps) > 0)[:, None]
        R = np.concatenate([np.eye(3)[None], random_rotations(rng, n_grasps - 1)])
    else:
        pts = rng.uniform([-0.12, -0.12, 0.5], [0.12, 0.12, 0.62], (n_points, 3)).astype(np.float32)
        t = pts[rng.integers(0, len(pts), n_grasps)]
        R = random_rotations(rng, n_grasps)
    grasps = GraspArray.from_components(R, t, widths=rng.uniform(0.01, 0.1, n_grasps),
                                        depths=rng.choice([0.01, 0.02, 0.04], n_grasps), heights=0.02)
    return pts, grasps


def _same(a, b):
    for f in ("planes", "group", "inside", "outside"):
        x, y = getattr(a, f), getattr(b, f)
        assert x.dtype == y.dtype and x.shape == y.shape, f
        assert x.tobytes() == y.tobytes(), f


@pytest.mark.parametrize("seed,lattice,cell,slots", [(0, False, 0.015, 12), (1, False, 0.004, 1), (2, True, 0.01, 5)])
def test_crop_kernel_equals_numpy_crop(seed, lattice, cell, slots):
    pts, grasps = _scene(seed, lattice=lattice)
    cfg = GraphConfig(crop_cell=cell, crop_slots=slots)
    index = PointIndex(pts, cell=cell, slots=slots)
    got, want = crop_regions(index, grasps, cfg), crop_regions_reference(index, grasps, cfg)
    _same(got, want)
    assert got.inside.any() and got.outside.any()
    np.testing.assert_array_equal(got.starts, np.r_[0, np.cumsum(np.bincount(want.group, minlength=len(grasps)))])


def test_crop_kernel_without_pairs():
    planes, group, inside, starts = crop_kernel(
        np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((1, 2, 3), np.float32), np.zeros((3, 3, 3), np.float32),
        np.zeros((3, 3), np.float32), *(np.zeros((3, 3), np.float32) for _ in range(4)), np.zeros(2, np.int64), 3)
    assert planes.shape == (3, 0) and len(group) == 0 and len(inside) == 0 and starts.tolist() == [0, 0, 0, 0]


@pytest.mark.parametrize("seed,lattice", [(3, False), (4, True)])
@pytest.mark.parametrize("m", [1, 5, 70])
def test_fps_kernel_equals_padded_numpy_fps(seed, lattice, m):
    pts, grasps = _scene(seed, lattice=lattice)
    cfg = GraphConfig(batch_size=7, max_batch_points=2000)  # many padded sub-batches on the NumPy side
    crop = crop_regions(PointIndex(pts, cell=cfg.crop_cell, slots=cfg.crop_slots), grasps, cfg)
    g = len(grasps)
    short = False
    refs = []
    for want_inside in (True, False):
        idx = np.flatnonzero(crop.inside == want_inside)
        ref = _fps_region(crop.planes[:, idx], crop.group[idx], g, m, cfg)
        ref = np.where(ref >= 0, idx[np.maximum(ref, 0)], -1)
        got = fps_groups_kernel(crop.planes, crop.starts, crop.inside, want_inside, m, np.empty((g, m), np.int64))
        np.testing.assert_array_equal(got, ref)
        assert (got >= 0).any()
        short |= bool((got < 0).any())
        refs.append(ref)
    assert short or m < 70  # regions with fewer than m points at m = 70
    # both regions in one pass, also with one region's count 0 (every pick -1) and unequal counts
    for m_in, m_out in ((m, m), (0, m), (m, 0), (m, max(m // 2, 1))):
        got_in, got_out = fps_regions_kernel(crop.planes, crop.starts, crop.inside, m_in, m_out,
                                             np.empty((g, m_in), np.int64), np.empty((g, m_out), np.int64))
        np.testing.assert_array_equal(got_in, refs[0][:, :m_in])
        np.testing.assert_array_equal(got_out, refs[1][:, :m_out])


@pytest.mark.parametrize("seed,lattice", [(5, False), (9, True)])  # lattice: duplicate nodes, distance ties
def test_assemble_kernel_equals_numpy_assembly(seed, lattice):
    pts, grasps = _scene(seed, lattice=lattice)
    cfg = GraphConfig()
    crop = crop_regions(PointIndex(pts, cell=cfg.crop_cell, slots=cfg.crop_slots), grasps, cfg)
    g = len(grasps)
    sel_in = fps_groups_kernel(crop.planes, crop.starts, crop.inside, True, 70, np.empty((g, 70), np.int64))
    sel_out = fps_groups_kernel(crop.planes, crop.starts, crop.inside, False, 70, np.empty((g, 70), np.int64))
    sel_out[::3] = -1  # graphs with inside nodes only,
    sel_in[1::5] = -1  # outside nodes only,
    sel_in[2, 1:] = -1  # a single node,
    sel_out[2] = -1
    sel_in[4, 3:] = -1  # fewer nodes than k + 1
    sel_out[4, 1:] = -1
    sel_out[6] = -1  # and none at all
    sel_in[6] = -1
    for k in (1, 5, 8):
        want = _assemble(crop.planes, sel_in, sel_out, k, 3)
        xyz, region, nbr, ptr, n_in = assemble_kernel(crop.planes, sel_in, sel_out, k)
        for name, a, b in (("xyz", xyz, want.node_xyz), ("region", region, want.node_region), ("nbr", nbr, want.nbr),
                           ("ptr", ptr, want.node_ptr), ("n_inside", n_in, want.n_inside)):
            np.testing.assert_array_equal(a, b, err_msg=name)
            assert a.shape == b.shape, name
    assert (np.diff(ptr) <= 4).any() and (np.diff(ptr) == 0).any()
    if lattice:  # the ties are really there: some node's two nearest are equally far
        base = np.repeat(ptr[:-1], np.diff(ptr))
        d = [((xyz - xyz[base + nbr[:, j].astype(np.int64)]) ** 2).sum(1) for j in range(2)]
        assert ((d[0] == d[1]) & (nbr[:, 0] != nbr[:, 1])).any()


def test_dense_knn_kernel_equals_numpy_knn():
    rng = np.random.default_rng(6)
    xyz = rng.normal(size=(9, 140, 3)).astype(np.float32)
    xyz[3, :40] = np.round(xyz[3, :40])  # duplicates and equal distances
    num = np.array([140, 0, 1, 40, 2, 5, 6, 139, 70])
    want = knn_planes(np.ascontiguousarray(np.moveaxis(xyz, 2, 0)), num, 5)
    np.testing.assert_array_equal(knn_dense_kernel(xyz, num, 5), want)


@pytest.mark.parametrize("threads", [1, 3])
def test_compiled_build_equals_numpy_build(threads):
    pts, grasps = _scene(8, 8000, 50)
    cfg = GraphConfig(threads=threads, crop_chunk=9)
    assert build_graphs(pts, grasps, config=cfg).equals(build_graphs(pts, grasps, config=cfg, compiled=False))


@pytest.mark.parametrize("seed,lattice,m_in,m_out,k", [(10, False, 70, 70, 5), (11, True, 70, 70, 5), (12, True, 3, 0, 8),
                                                       (13, False, 0, 4, 1)])
def test_fused_chunk_kernel_equals_staged_kernels(seed, lattice, m_in, m_out, k):
    """build_chunk_kernel (what build_graphs runs) equals the three staged kernels, each tested above against
    NumPy: ties and duplicates (lattice), fewer points than m, grasps with no points, one region switched off."""
    from gtg_data.graphs.build import _build_chunk, _build_chunk_staged

    pts, grasps = _scene(seed, lattice=lattice)
    far = GraspArray.from_components(np.eye(3)[None], np.array([[5.0, 5.0, 5.0]]), widths=0.05, depths=0.02,
                                     heights=0.02)  # a grasp far from every point: an empty graph
    grasps = GraspArray(np.concatenate([grasps.array[:7], far.array, grasps.array[7:]]))
    cfg = GraphConfig(max_inside=m_in, max_outside=m_out, k=k)
    index = PointIndex(pts, cell=cfg.crop_cell, slots=cfg.crop_slots)
    got, want = _build_chunk(index, grasps, cfg), _build_chunk_staged(index, grasps, cfg)
    assert got.equals(want)
    counts = got.num_nodes
    assert counts[7] == 0 and counts.max() > 0
    if m_in and m_out:
        assert (counts < m_in + m_out).any() and (counts == m_in + m_out).any()


@pytest.mark.parametrize("seed,lattice,cell,slots", [(14, False, 0.015, 12), (15, True, 0.01, 5), (16, False, 0.004, 1)])
def test_candidate_rows_kernel_equals_numpy_prefilter(seed, lattice, cell, slots):
    from gtg_data.graphs.regions import _crop_setup

    pts, grasps = _scene(seed, lattice=lattice)
    cfg = GraphConfig(crop_cell=cell, crop_slots=slots)
    index = PointIndex(pts, cell=cell, slots=slots)
    *_, group, row = _crop_setup(index, grasps, cfg)
    *_, want_group, want_row = _crop_setup(index, grasps, cfg, compiled=False)
    np.testing.assert_array_equal(group, want_group)
    np.testing.assert_array_equal(row, want_row)
    assert group.dtype == want_group.dtype and row.dtype == want_row.dtype
    assert len(row) > 0 and len(np.unique(group)) > 1
