"""The label stage's compiled kernels equal their NumPy references bit for bit on seeded data."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from gtg_data.grasp import GraspArray
from gtg_data.graspnet.sdf import SdfGrid, _parse_values, _parse_values_arrow
from gtg_data.labels import SceneModel, load_gripper
from gtg_data.labels.collision import count_points, count_points_reference
from gtg_data.labels.physics import assign_objects, collision_and_empty
from gtg_data.labels.sdf_contacts import SdfContactConfig, SdfField, sdf_jaws
from gtg_data.testing.scenes import surface_points


def random_grasps(rng, centres, n, spread=0.02) -> GraspArray:
    t = centres[rng.integers(0, len(centres), n)] + rng.normal(0, spread, (n, 3))
    R = Rotation.random(n, random_state=int(rng.integers(1 << 31))).as_matrix()
    return GraspArray.from_components(R, t, rng.uniform(0.0, 0.1, n), depths=rng.choice([0.01, 0.02, 0.03, 0.04], n),
                                      heights=rng.choice([0.02, 0.03], n), scores=rng.random(n))


def two_object_scene() -> SceneModel:
    """A box and a cylinder side by side on the table (camera frame = table frame, z up)."""
    box = trimesh.creation.box(extents=(0.05, 0.07, 0.09))
    cyl = trimesh.creation.cylinder(radius=0.03, height=0.1, sections=48)
    poses = [np.eye(4), np.eye(4)]
    poses[0][:3, 3] = [0.0, 0.0, 0.046]
    poses[1][:3, :3] = Rotation.from_euler("x", 90, degrees=True).as_matrix()  # lying on its side
    poses[1][:3, 3] = [0.07, 0.01, 0.031]
    pts = [surface_points(m, 20000, seed=i) for i, m in enumerate((box, cyl))]
    return SceneModel([3, 8], poses, pts, meshes=[box, cyl], table_to_camera=np.eye(4))


@pytest.mark.parametrize("gripper", ["evaluator", "baseline", "full_body"])
@pytest.mark.parametrize("empty_points", ["all", "object"])
def test_collision_kernel_equals_reference(gripper, empty_points):
    rng = np.random.default_rng(7)
    scene = two_object_scene()
    g = random_grasps(rng, np.concatenate(scene.object_points), 1500)
    grip = load_gripper(gripper)
    obj = assign_objects(g.translations, scene)
    fast = collision_and_empty(g, scene, grip, obj, empty_points=empty_points)
    ref = collision_and_empty(g, scene, grip, obj, empty_points=empty_points, compiled=False)
    for a, b in zip(fast, ref):
        np.testing.assert_array_equal(a, b)
    assert fast[0].any() and (~fast[0] & ~fast[1]).any()  # both outcomes occur, so the test can fail


def test_count_points_kernel_equals_reference():
    rng = np.random.default_rng(3)
    pts = rng.uniform(-0.1, 0.1, (6000, 3))
    g = random_grasps(rng, pts, 800, spread=0.005)
    mask = rng.random(len(pts)) < 0.5
    grip = load_gripper("evaluator")
    args = (g.rotations, g.translations, g.widths, g.depths, g.heights, pts, grip)
    for inner in (None, mask):
        a = count_points(*args, inner)
        b = count_points_reference(*args, inner)
        np.testing.assert_array_equal(a.part, b.part)
        np.testing.assert_array_equal(a.n_collision, b.n_collision)
        np.testing.assert_array_equal(a.n_inner, b.n_inner)
        assert (a.part >= 0).any() and (a.n_inner > 0).any()


def rounded_box_grid(res=0.002, dim=40) -> SdfGrid:
    """An SDF of a rounded box (curved and flat parts) on a grid whose padding is small (lines leave it)."""
    origin = np.full(3, -res * (dim - 1) / 2)
    idx = np.stack(np.meshgrid(*(np.arange(dim),) * 3, indexing="ij"), axis=-1)
    p = origin + res * idx
    q = np.abs(p) - np.array([0.02, 0.012, 0.008])
    outside = np.linalg.norm(np.maximum(q, 0), axis=-1) + np.minimum(q.max(axis=-1), 0)
    return SdfGrid(data=outside - 0.006, origin=origin, resolution=res, source="<rounded box>")


@pytest.mark.parametrize("config", [SdfContactConfig(), SdfContactConfig(snap_to_grid=False, off_grid="surface_all"),
                                    SdfContactConfig(linear_threshold=0.0, float32_points=False)])
def test_sdf_contact_kernels_equal_reference(config):
    grid = rounded_box_grid()
    fast, ref = SdfField(grid, config), SdfField(grid, config, compiled=False)
    rng = np.random.default_rng(11)
    coords = rng.uniform(-3, grid.data.shape[0] + 3, (20000, 3))  # in, on the edge layer and off the grid
    np.testing.assert_array_equal(fast.values(coords), ref.values(coords))
    n = 3000
    centres = rng.normal(0, 0.012, (n, 3))
    axes = Rotation.random(n, random_state=5).as_matrix()[:, :, 1]
    widths = rng.uniform(0.01, 0.1, n)
    a, b = sdf_jaws(fast, centres, axes, widths), sdf_jaws(ref, centres, axes, widths)
    for name in ("p1", "n1", "hit1", "p2", "n2", "hit2"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert a.hit1.mean() > 0.3 and (~a.hit1).any()


def test_sdf_parser_matches_pyarrow_bit_for_bit(tmp_path):
    rng = np.random.default_rng(2)
    v = np.concatenate([rng.normal(0, 0.05, 3000), rng.normal(0, 1e-6, 500), [0.0, 1e-30, 123456.0]])
    lines = [f"{x:.7f}" for x in v[:1000]] + [f"{x:.17g}" for x in v[1000:2000]] + [f"{x:e}" for x in v[2000:]]
    lines += ["-0.0000000", "00.0658264", "+1.5E-3", "  7 ", "3."]
    body = ("\n".join(lines) + "\n").encode()
    n = len(lines)
    a, b = _parse_values(tmp_path / "x.sdf", body, n), _parse_values_arrow(tmp_path / "x.sdf", body, n)
    np.testing.assert_array_equal(a.view(np.int64), b.view(np.int64))
    assert np.signbit(a[n - 5])  # "-0" stays a negative zero
    # outside the exact fast path (too many digits): the pyarrow path gives the same, correctly rounded, value
    long = b"0.12345678901234567890123\n"
    assert _parse_values(tmp_path / "x.sdf", long, 1)[0] == float(long)
