"""The evaluator's contact search on hand-built signed distance grids with known answers (graspnet.md §c.5)."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from gtg_data.graspnet.sdf import SdfGrid
from gtg_data.labels import LabelConfig, SceneModel, quantize_mu, relabel
from gtg_data.labels.contacts import contact_angles, min_friction
from gtg_data.labels.sdf_contacts import SdfContactConfig, SdfField, sdf_jaws

EVAL_GRID = (0.2, 0.4, 0.6, 0.8, 1.0, 1.2)
RES = 0.001
H = 0.02  # slab half thickness


def grid_of(fn, half=0.04, res=RES) -> SdfGrid:
    """SdfGrid (float64 values) of fn(points (..., 3)) on a cube [-half, half]^3 at cell size res."""
    n = int(round(2 * half / res)) + 1
    origin = np.full(3, -half)
    idx = np.stack(np.meshgrid(*(np.arange(n),) * 3, indexing="ij"), axis=-1)
    return SdfGrid(data=fn(origin + res * idx), origin=origin, resolution=res, source="<test>")


def slab(kappa: float):
    """Slab |x| <= H with a quadratic profile across it (kappa = 0: an exactly linear SDF)."""
    def fn(p):
        s = np.abs(p[..., 0]) - H
        return s + kappa * s * s
    return fn


def one_grasp(field, theta_deg, width=0.07, center=(0.0, 0.0, 0.0)):
    th = np.deg2rad(theta_deg)
    axis = np.array([[np.cos(th), np.sin(th), 0.0]])
    return sdf_jaws(field, np.array([center], float), axis, np.array([width]))


@pytest.mark.parametrize("deg, grid_answer", [(0, 0.2), (30, 0.6), (40, 1.0), (55, -1.0)])
def test_flat_face_cone_angles(deg, grid_answer):
    field = SdfField(grid_of(slab(5.0)))
    c = one_grasp(field, deg)
    assert c.hit1[0] and c.hit2[0]
    # contacts on the faces x = -H and x = +H, normals along x
    np.testing.assert_allclose([c.p1[0, 0], c.p2[0, 0]], [-H, H], atol=2e-5)
    np.testing.assert_allclose(np.abs(c.n1[0]), [1, 0, 0], atol=1e-6)
    mu = min_friction(c)
    np.testing.assert_allclose(mu, np.tan(np.deg2rad(deg)), atol=1e-5)
    assert quantize_mu(mu, EVAL_GRID)[0] == grid_answer


def test_exactly_linear_sdf_gives_no_contact_unless_the_quirk_is_off():
    grid = grid_of(slab(0.0))
    c = one_grasp(SdfField(grid), 20)
    assert not c.hit1[0] and not c.hit2[0] and np.isinf(min_friction(c)[0])
    c = one_grasp(SdfField(grid, SdfContactConfig(linear_threshold=0.0)), 20)
    assert c.hit1[0] and c.hit2[0]
    np.testing.assert_allclose(min_friction(c), np.tan(np.deg2rad(20)), atol=1e-5)


def test_sphere_offset_line_meets_the_radial_normal():
    r, b = 0.02, 0.005
    field = SdfField(grid_of(lambda p: np.linalg.norm(p, axis=-1) - r))
    c = one_grasp(field, 0, width=0.07, center=(0.0, b, 0.0))
    assert c.hit1[0] and c.hit2[0]
    x = np.sqrt(r * r - b * b)
    np.testing.assert_allclose([c.p1[0, 0], c.p2[0, 0]], [-x, x], atol=5e-5)
    a1, a2, ok = contact_angles(c)
    assert ok[0]
    # the tangent plane fitted to the surface points 1.5 cells around the contact leans a little (curvature):
    # within 3 deg of the radial normal, and exactly what dex-net's per-point loop gives
    np.testing.assert_allclose([a1[0], a2[0]], np.arcsin(b / r), atol=np.deg2rad(3.0))
    ref = reference_normal(field, field.to_grid(c.p1[0]))
    np.testing.assert_allclose(np.abs(c.n1[0] @ ref), 1.0, atol=1e-6)
    assert quantize_mu(min_friction(c), EVAL_GRID)[0] == 0.4  # tan(14.5..17.5 deg) < 0.4


def reference_normal(field, coords):
    """Sdf3D.surface_normal written as dex-net does, one offset at a time (the plain baseline)."""
    delta = 1.5
    X = []
    for dx in (-delta, 0.0, delta):
        for dy in (-delta, 0.0, delta):
            for dz in (-delta, 0.0, delta):
                d = np.array([dx, dy, dz])
                if np.any(d != 0):
                    d = delta * d / np.linalg.norm(d)
                v = field.values((coords + d)[None])[0]
                if abs(v) < field.thresh:
                    X.append([*(coords + d), v])
    X.sort(key=lambda x: x[3])
    X = np.array(X)[:, :3]
    U, _, _ = np.linalg.svd((X - X.mean(axis=0)).T)
    return U[:, 2]


def test_rim_normal_is_tilted_where_the_mesh_face_normal_is_not():
    b = np.array([0.02, 0.015, 0.02])

    def box(p):  # exact SDF of the box |x| <= b
        q = np.abs(p) - b
        return np.linalg.norm(np.maximum(q, 0), axis=-1) + np.minimum(q.max(axis=-1), 0)

    field = SdfField(grid_of(box))
    # the closing line runs along x in the plane of the top face y = b_y: it meets the x faces at their rims
    c = one_grasp(field, 0, width=0.07, center=(0.0, b[1], 0.0))
    assert c.hit1[0] and c.hit2[0]
    a1, a2, ok = contact_angles(c)
    assert ok[0] and np.rad2deg(a1[0]) > 20 and np.rad2deg(a2[0]) > 20
    # the face normal of the mesh there is along x (alpha 0): the SDF model scores the rim worse
    mesh = trimesh.creation.box(extents=2 * b)
    scene = SceneModel([0], [np.eye(4)], [mesh.vertices], meshes=[mesh], table_to_camera=None, voxel_size=None)
    from gtg_data.labels.contacts import cast_jaws

    cm = cast_jaws(scene.raycaster(0), np.array([[0.0, b[1] - 1e-6, 0.0]]), np.array([[1.0, 0, 0]]), np.array([0.07]))
    assert cm.hit1[0] and min_friction(cm)[0] < 1e-3 < min_friction(c)[0]


def test_lines_leaving_the_grid():
    field = SdfField(grid_of(slab(5.0), half=0.03), SdfContactConfig(off_grid="surface_all"))
    # jaws start 5 cm out, beyond the grid (half size 3 cm): the walk enters the grid and finds the faces
    wide = one_grasp(field, 20, width=0.1)
    narrow = one_grasp(field, 20, width=0.055)
    assert wide.hit1[0] and wide.hit2[0] and narrow.hit1[0]
    np.testing.assert_allclose(wide.p1, narrow.p1, atol=2e-5)
    np.testing.assert_allclose(min_friction(wide), min_friction(narrow), atol=1e-4)
    # a line wholly beside the grid finds nothing
    miss = one_grasp(field, 0, width=0.1, center=(0.0, 0.05, 0.0))
    assert not miss.hit1[0] and np.isinf(min_friction(miss)[0])
    # off-grid value: distance to the nearest surface cell plus that cell's value (positive out here)
    p = np.array([[0.05, 0.0, 0.0]])
    v = field.values(field.to_grid(p))[0]
    surf = np.argwhere(np.abs(field.data) < field.thresh)
    d = np.linalg.norm(field.grid.to_object(surf) - p, axis=1)
    k = np.argmin(d)
    assert v == pytest.approx(d[k] + field.data[tuple(surf[k])], abs=1e-9)


def test_trilinear_values_and_corners_beyond_the_grid_count_zero():
    grid = grid_of(lambda p: p[..., 0] + 2 * p[..., 1] - 3 * p[..., 2], half=0.005)
    field = SdfField(grid)
    pts = np.array([[0.0011, -0.0023, 0.0004], [-0.004, 0.001, 0.0035]])
    np.testing.assert_allclose(field.values(field.to_grid(pts)), pts @ [1, 2, -3], atol=1e-12)
    n = grid.dims[0]
    edge = np.array([[n - 1 + 0.5 - 1e-9, 2.0, 2.0]])  # in the last cell layer: snapped to the last plane
    lo = grid.data[n - 1, 2, 2]
    assert field.values(edge)[0] == pytest.approx(lo, rel=1e-9)
    inner = np.array([[n - 1.5, 2.25, 2.0]])  # between planes n-2 and n-1: a plain blend
    want = 0.5 * (0.75 * grid.data[n - 2, 2, 2] + 0.25 * grid.data[n - 2, 3, 2]) + \
        0.5 * (0.75 * grid.data[n - 1, 2, 2] + 0.25 * grid.data[n - 1, 3, 2])
    assert field.values(inner)[0] == pytest.approx(want, rel=1e-9)
    unsnapped = SdfField(grid, SdfContactConfig(snap_to_grid=False))  # without the snap: upper corners count 0
    assert unsnapped.values(edge)[0] == pytest.approx(0.5 * lo, rel=1e-6)


def test_float32_poses_move_grasps_as_the_evaluator_does():
    from gtg_data.labels.physics import _to_object_float32_pose

    rng = np.random.default_rng(3)
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    T = np.eye(4)
    T[:3, :3] = [[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                 [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                 [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]]
    T[:3, 3] = [0.1, -0.2, 0.65]
    c, a = rng.normal(scale=0.1, size=(5, 3)), rng.normal(size=(5, 3))
    c_obj, a_obj = _to_object_float32_pose(T, c, a)
    T32 = T.astype(np.float32)
    inv32 = np.linalg.inv(T32)
    assert inv32.dtype == np.float32  # the evaluator's inverse is computed in float32
    want = (inv32.astype(np.float64) @ np.c_[c, np.ones(5)].T).T[:, :3]  # eval_utils.transform_points
    np.testing.assert_allclose(c_obj, want, rtol=0, atol=1e-15)
    np.testing.assert_allclose(a_obj, (T32[:3, :3].T.astype(np.float64) @ a.T).T, rtol=0, atol=1e-15)
    exact = (c - T[:3, 3]) @ T[:3, :3]
    assert 0 < np.abs(c_obj - exact).max() < 1e-6  # ~1e-8 m away from the exact transform


def test_relabel_uses_the_sdf_by_default_and_mesh_on_request():
    r = 0.03
    mesh = trimesh.creation.icosphere(subdivisions=4, radius=r)
    grid = grid_of(lambda p: np.linalg.norm(p, axis=-1) - r, half=0.04)
    pose = np.eye(4)
    scene = SceneModel([3], [pose], [mesh.vertices], meshes=[mesh], table_to_camera=None, voxel_size=0.008, sdfs=[grid])
    from gtg_data.grasp import GraspArray

    R = np.stack([np.array([[0, 0, 1.0], [0, 1.0, 0], [-1.0, 0, 0]])] * 2)  # approach -z... closing y
    t = np.array([[0.0, 0.0, 0.0], [0.012, 0.0, 0.0]])
    g = GraspArray.from_components(R, t, np.full(2, 0.08), depths=np.zeros(2), heights=0.02, scores=np.array([0.9, 0.8]), object_ids=-1)
    sdf = relabel(g, scene, LabelConfig())
    mesh_r = relabel(g, scene, LabelConfig(contacts="mesh"))
    assert not sdf.empty.any()
    # the off-centre line (1.2 cm): both see ~arcsin(0.4) = 23.6 deg; mesh face normals differ slightly
    assert np.tan(np.deg2rad(20)) < sdf.mu_min[1] < np.tan(np.deg2rad(27))
    assert np.tan(np.deg2rad(20)) < mesh_r.mu_min[1] < np.tan(np.deg2rad(27))
    assert scene.sdf_hashes() == {3: grid.content_hash}
    from gtg_data.labels import label_metadata

    meta = label_metadata(LabelConfig(), scene=scene)
    assert meta["contacts"] == "sdf" and meta["sdf_hashes"] == {"3": grid.content_hash}


def test_config_checks_and_round_trip():
    from gtg_data.config import from_dict, to_dict

    with pytest.raises(ValueError, match="contacts"):
        LabelConfig(contacts="rays")
    with pytest.raises(ValueError, match="off_grid"):
        SdfContactConfig(off_grid="clamp")
    cfg = LabelConfig(sdf=SdfContactConfig(linear_threshold=0.0))
    assert from_dict(LabelConfig, to_dict(cfg)) == cfg


def test_faceted_cylinder_loses_contacts_to_the_linear_sdf_quirk():
    """A 32-facet elliptic cylinder (the shape of pybullet's toys/cylinder.obj: 11.6 x 5.8 cm section, 7.7 cm
    long). Grasps feasible with mesh contacts that the evaluator's SDF search rejects (mu_min = inf) lose their
    contact to quirk 8 alone: along a flat facet or cap the signed distance is exactly linear and graspnetAPI's
    find_zero_crossing_quadratic returns None for |a| < 1e-10 even when the fit has a root. With the quirk off
    the contacts are found (all but 1 of 273 at GraspNet's 100^3 grid and 12 label points; most on the coarser
    grid used here); dense labels made with the SDF model label those grasps -1, as relabel does."""
    from gtg_data.graspnet.sdf import sdf_from_mesh
    from gtg_data.labels import load_gripper
    from gtg_data.labels.dense import DenseLabelConfig, expand_object_grasps, object_dense_labels

    mesh = trimesh.creation.cylinder(radius=1.0, height=0.077, sections=32)
    mesh.apply_transform(np.diag([0.0578, 0.0289, 1.0, 1.0]))
    pts, _ = trimesh.sample.sample_surface(mesh, 8000, seed=0)
    grip = load_gripper("evaluator")
    grid = sdf_from_mesh(mesh, dim=60)
    by_mesh = object_dense_labels(mesh, pts, 2, gripper=grip, seed=0, config=DenseLabelConfig(contacts="mesh"))
    by_sdf = object_dense_labels(mesh, pts, 2, gripper=grip, seed=0, sdf=grid)
    np.testing.assert_array_equal(by_mesh["offsets"], by_sdf["offsets"])
    feasible = np.argwhere(~by_mesh["collision"] & (by_mesh["scores"] > 0))
    g = expand_object_grasps(by_mesh["points"], by_mesh["offsets"], np.eye(4), range(2))
    flat = np.ravel_multi_index(tuple(feasible.T), by_mesh["scores"].shape)
    R = g.rotations[flat].astype(np.float64)
    centres = g.translations[flat].astype(np.float64) + g.depths[flat].astype(np.float64)[:, None] * R[:, :, 0]
    widths = g.widths[flat].astype(np.float64)
    mu = min_friction(sdf_jaws(SdfField(grid), centres, R[:, :, 1], widths))
    lost = np.isinf(mu)
    assert lost.sum() >= 5  # contacts the evaluator does not find
    mu_lin = min_friction(sdf_jaws(SdfField(grid, SdfContactConfig(linear_threshold=0.0)), centres, R[:, :, 1],
                                   widths))
    assert np.isfinite(mu_lin[lost]).mean() >= 0.75  # ... mostly found once exactly linear fits are accepted
    assert (by_sdf["scores"][tuple(feasible[lost].T)] == -1).all()  # the SDF labels say so, as relabel will
