"""Relabelling: gripper files, collision/empty, force closure, classes and scores."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from gtg_data.errors import SchemaError
from gtg_data.label_classes import CLASS_COLLISION, CLASS_FEASIBLE, CLASS_LOW_QUALITY
from gtg_data.labels import LabelConfig, SceneModel, load_gripper, quantize_mu, relabel
from gtg_data.labels.contacts import cast_jaws, min_friction
from gtg_data.testing.scenes import box_mesh, box_on_table_scene, grasps, surface_points

EVAL_GRID = (0.2, 0.4, 0.6, 0.8, 1.0, 1.2)
# The hand-made boxes have exactly flat faces: on their SDF the evaluator's contact search finds no contact
# (quirk §c.8.8, tested in test_sdf_contacts.py), so these mesh-geometry tests use the ray-cast contacts.
MESH = LabelConfig(contacts="mesh")
DOWN = (0, 0, -1)
TOP = 0.101  # box top z in box_on_table_scene


# ---------------------------------------------------------------- gripper files


def test_builtin_grippers_load_with_spec_geometry():
    ev = load_gripper("evaluator")
    assert ev.part_names == ("left_finger", "right_finger", "palm")
    b = ev.all_bounds([0.06], [0.03], [0.05])[0]  # height column ignored by the evaluator gripper
    np.testing.assert_allclose(b[0], [-0.02, 0.03, -0.04, -0.03, -0.01, 0.01])
    np.testing.assert_allclose(b[2], [-0.03, -0.02, -0.04, 0.04, -0.01, 0.01])
    np.testing.assert_allclose(b[3], [-0.02, 0.03, -0.03, 0.03, -0.01, 0.01])
    assert ev.closed_flags()[3].tolist() == [False, False, True, True, False, False]
    assert ev.workspace_rule == "object_aabb" and ev.workspace_margin == 0.05
    bl = load_gripper("baseline")
    bb = bl.all_bounds([0.06], [0.03], [0.04])[0]
    np.testing.assert_allclose(bb[0], [-0.03, 0.03, -0.04, -0.03, -0.02, 0.02])  # fingers d-0.06..d, |z|<h/2
    np.testing.assert_allclose(bb[3, :2], [-0.07, -0.04])  # approach d-0.10 .. d-0.07
    # the baseline's collision volume formula of §d.4 (h=0.04, w=0.06, approach_dist 0.03)
    h, w = 0.04, 0.06
    v = 2 * h * 0.06 * 0.01 + h * (w + 0.02) * 0.01 + h * (w + 0.02) * 0.03
    np.testing.assert_allclose(bl.collision_volume([w], [0.03], [h]), [v])
    assert "stem" in load_gripper("full_body").part_names


def test_gripper_schema_errors_name_file_and_key(tmp_path):
    src = (load_gripper("evaluator").source)
    text = open(src).read()
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace("min_points = 10", "min_points = 0"))
    with pytest.raises(SchemaError, match=r"bad.toml.*empty.min_points.*minimum"):
        load_gripper(bad)
    bad.write_text(text.replace('x_min = { const = -0.03 }', 'x_min = { const = -0.03, q = 1 }'))
    with pytest.raises(SchemaError, match=r"boxes\[2\].x_min.*unknown key"):
        load_gripper(bad)
    bad.write_text(text.replace('rule = "count"       # collided', 'rule = "sum"       # collided'))
    with pytest.raises(SchemaError, match=r"collision.rule"):
        load_gripper(bad)
    with pytest.raises(SchemaError, match="not found"):
        load_gripper(tmp_path / "missing.toml")


# ---------------------------------------------------------------- force closure


def _raycaster(mesh):
    scene = SceneModel([0], [np.eye(4)], [mesh.vertices], meshes=[mesh], table_to_camera=None, voxel_size=None)
    return scene.raycaster(0)


@pytest.mark.parametrize("deg, grid_answer", [(0, 0.2), (10, 0.2), (30, 0.6), (40, 1.0), (55, -1.0)])
def test_force_closure_across_a_box(deg, grid_answer):
    rc = _raycaster(box_mesh())
    th = np.deg2rad(deg)
    axis = np.array([[np.cos(th), np.sin(th), 0.0]])
    c = cast_jaws(rc, np.zeros((1, 3)), axis, np.array([0.1]))
    assert c.hit1[0] and c.hit2[0]
    np.testing.assert_allclose(c.p1[0, 0], -0.02, atol=1e-6)
    mu = min_friction(c)
    np.testing.assert_allclose(mu, np.tan(th), atol=1e-5)
    assert quantize_mu(mu, EVAL_GRID)[0] == grid_answer


def test_sphere_through_centre_gives_smallest_value():
    s = trimesh.creation.icosphere(subdivisions=4, radius=0.03)
    rc = _raycaster(s)
    rng = np.random.default_rng(0)
    axes = rng.normal(size=(20, 3))
    mu = min_friction(cast_jaws(rc, np.zeros((20, 3)), axes, np.full(20, 0.1)))
    assert np.all(mu < 0.1)
    assert np.all(quantize_mu(mu, EVAL_GRID) == 0.2)


def test_jaw_missing_the_object_is_not_force_closure():
    rc = _raycaster(box_mesh())
    # closing line 0.2 m beside the box; and a width too small to reach the faces from outside
    c = cast_jaws(rc, np.array([[0.0, 0.2, 0.0]]), np.array([[1.0, 0, 0]]), np.array([0.1]))
    assert not c.hit1[0] and np.isinf(min_friction(c)[0])
    assert quantize_mu(np.array([np.inf]), EVAL_GRID)[0] == -1


# ---------------------------------------------------------------- collision / empty / classes


def test_collision_cases_and_classes():
    scene = box_on_table_scene()
    g = grasps([
        (DOWN, (1, 0, 0), (0, 0, TOP), 0.06, 0.02),          # clean top-down grasp across the 4 cm side
        (DOWN, (1, 0, 0), (0, 0, TOP), 0.015, 0.02),         # both fingers in the box top
        (DOWN, (1, 0, 0), (-0.03, 0, TOP), 0.04, 0.02),      # right finger only
        (DOWN, (1, 0, 0), (0, 0, TOP - 0.025), 0.06, 0.02),  # palm in the box top
        (DOWN, (1, 0, 0), (0.05, 0, 0.005), 0.02, 0.02),     # fingers in the table
        (DOWN, (1, 0, 0), (0, 0, 0.3), 0.06, 0.02),          # empty: nothing between the jaws
    ])
    r = relabel(g, scene, MESH)
    assert r.collision.tolist() == [False, True, True, True, True, False]
    assert r.part.tolist() == [-1, 0, 1, 2, 0, -1]
    assert not r.empty[0] and not r.empty[3] and r.empty[5]
    assert r.cls.tolist() == [CLASS_FEASIBLE] + [CLASS_COLLISION] * 5
    assert r.score[0] == pytest.approx(1.0)  # normals along the closing line: mu_min ~ 0
    assert r.mu_min[0] < 0.05 and np.isinf(r.mu_min[5])
    assert np.all(r.score[1:] == -1.0)
    assert r.object_id.tolist() == [5] * 6
    assert set(r.to_dict()) == {"score", "cls", "mu_min", "collision", "empty", "object_id", "part"}
    # without the table the table grasp is no longer a collision
    r2 = relabel(g[4], box_on_table_scene(table=False), MESH)
    assert not r2.collision[0]


def test_low_quality_and_linear_score():
    # a slanted closing line across the 4 cm faces: mu_min = tan(angle)
    scene = box_on_table_scene(table=False)
    rows = []
    for deg in (20, 45, 60):
        th = np.deg2rad(deg)
        rows.append((DOWN, (np.cos(th), np.sin(th), 0), (0, 0, TOP), 0.1, 0.02))
    r = relabel(grasps(rows), scene, MESH)
    assert not r.collision.any() and not r.empty.any()
    np.testing.assert_allclose(r.mu_min, np.tan(np.deg2rad([20, 45, 60])), atol=1e-4)
    # 20 deg: mu 0.364 -> grid 0.4 -> (1.2-0.4)/1.1; 45 deg: 1.0 -> 0.2/1.1; 60 deg: 1.73 > 1.2 -> low quality
    np.testing.assert_allclose(r.score[:2], [0.8 / 1.1, 0.2 / 1.1], atol=1e-6)
    assert r.cls.tolist() == [CLASS_FEASIBLE, CLASS_FEASIBLE, CLASS_LOW_QUALITY]
    assert r.score[2] == -0.5
    rc = relabel(grasps(rows), scene, LabelConfig(quantize=False, contacts="mesh"))
    np.testing.assert_allclose(rc.score[:2], (1.2 - np.tan(np.deg2rad([20, 45]))) / 1.1, atol=1e-4)


def test_width_is_clipped_and_config_checked():
    with pytest.raises(ValueError, match="mu_max"):
        LabelConfig(mu_max=1.0)
    with pytest.raises(ValueError, match="mu_grid"):
        LabelConfig(mu_grid=(0.5, 0.2))
    with pytest.raises(ValueError, match="collision_mode"):
        LabelConfig(collision_mode="mesh")
    from gtg_data.config import from_dict, to_dict

    assert from_dict(LabelConfig, to_dict(LabelConfig())) == LabelConfig()  # metadata round trip
    scene = box_on_table_scene(table=False)
    g = grasps([(DOWN, (1, 0, 0), (0, 0, TOP), 0.3, 0.02)])  # 0.3 clipped to 0.1: still clean
    r = relabel(g, scene, MESH)
    assert not r.collision[0] and r.cls[0] == CLASS_FEASIBLE


def test_scene_indices_of_maps_ids_like_index_of():
    m1, m2 = box_mesh(), box_mesh()
    p2 = np.eye(4)
    p2[0, 3] = 0.5
    scene = SceneModel([7, 3], [np.eye(4), p2], [surface_points(m1), surface_points(m2, seed=1)], meshes=[m1, m2])
    ids = [3, 7, 5, 3, -1]
    assert scene.indices_of(ids).tolist() == [1, 0, -1, 1, -1]
    assert scene.indices_of(ids, missing=-9).tolist() == [1, 0, -9, 1, -9]
    assert [scene.index_of(i) for i in (3, 7)] == scene.indices_of([3, 7]).tolist()
    assert scene.indices_of([]).shape == (0,)


def test_assignment_is_nearest_point_without_limit():
    m1, m2 = box_mesh(), box_mesh()
    p1, p2 = np.eye(4), np.eye(4)
    p2[0, 3] = 0.5
    scene = SceneModel([3, 7], [p1, p2], [surface_points(m1), surface_points(m2, seed=1)], meshes=[m1, m2])
    g = grasps([(DOWN, (1, 0, 0), (0.1, 0, 0.2), 0.06, 0.02), (DOWN, (1, 0, 0), (0.45, 0, 5.0), 0.06, 0.02)])
    r = relabel(g, scene, MESH)
    assert r.object_id.tolist() == [3, 7]
    assert r.empty.all()
    with pytest.raises(ValueError, match=r"\[-1\]"):
        relabel(g, scene, LabelConfig(assign="column", contacts="mesh"))


def test_gripper_choice_changes_collisions():
    scene = box_on_table_scene()
    # approach tilted 45 deg upwards toward the box: fingers and palm clear the table, the full-body wrist
    # stem behind the palm reaches down into it
    a = (-np.sqrt(0.5), 0, np.sqrt(0.5))
    g = grasps([(a, (0, 1, 0), (0.02, 0, 0.04), 0.1, 0.01)])
    ev = relabel(g, scene, LabelConfig(gripper="evaluator", contacts="mesh"))
    fb = relabel(g, scene, LabelConfig(gripper="full_body", contacts="mesh"))
    assert not ev.collision[0]
    assert fb.collision[0] and fb.part[0] == 3
    assert load_gripper("full_body").part_names[3] == "stem"


def test_exact_fcl_mode_agrees_on_clear_cases():
    scene = box_on_table_scene()
    g = grasps([
        (DOWN, (1, 0, 0), (0, 0, TOP), 0.06, 0.02),
        (DOWN, (1, 0, 0), (0, 0, TOP), 0.015, 0.02),
        (DOWN, (1, 0, 0), (-0.03, 0, TOP), 0.04, 0.02),
        (DOWN, (1, 0, 0), (0, 0, TOP - 0.025), 0.06, 0.02),
        (DOWN, (1, 0, 0), (0.05, 0, 0.005), 0.02, 0.02),
        (DOWN, (1, 0, 0), (0, 0, 0.3), 0.06, 0.02),
    ])
    r = relabel(g, scene, LabelConfig(collision_mode="exact", contacts="mesh"))
    assert r.collision.tolist() == [False, True, True, True, True, False]
    assert r.part.tolist() == [-1, 0, 1, 2, 0, -1]
    assert r.empty[5] and r.cls[5] == CLASS_COLLISION


def test_baseline_gripper_density_rule():
    # the baseline detector's density thresholds assume a cloud voxelised at its 0.005 voxel size
    mesh = box_mesh()
    pose = np.eye(4)
    pose[2, 3] = 0.051
    scene = SceneModel([5], [pose], [surface_points(mesh, 60000)], meshes=[mesh], table_to_camera=np.eye(4), voxel_size=0.005)
    g = grasps([
        (DOWN, (1, 0, 0), (0, 0, TOP - 0.02), 0.06, 0.02),   # fingertips 4 cm down the sides: clean
        (DOWN, (1, 0, 0), (0, 0, TOP - 0.06), 0.06, 0.02),   # palm (d-0.07..d-0.06) inside the box top
        (DOWN, (1, 0, 0), (0, 0, 0.3), 0.06, 0.02),          # free space: empty
    ])
    r = relabel(g, scene, LabelConfig(gripper="baseline", contacts="mesh"))
    assert r.collision.tolist() == [False, True, False]
    assert r.part[1] == 2 and r.empty.tolist() == [False, False, True]
    assert r.cls[0] == CLASS_FEASIBLE


def test_count_points_matches_a_per_grasp_loop():
    from scipy.spatial.transform import Rotation

    from gtg_data.labels.collision import count_points

    rng = np.random.default_rng(3)
    pts = rng.uniform(-0.1, 0.1, (3000, 3))
    n = 300
    R = Rotation.random(n, random_state=3).as_matrix()
    t = rng.uniform(-0.1, 0.1, (n, 3))
    w, d, h = rng.uniform(0.0, 0.1, n), rng.choice([0.01, 0.04], n), np.full(n, 0.02)
    grip = load_gripper("full_body")
    c = count_points(R, t, w, d, h, pts, grip, chunk=37)
    b = grip.all_bounds(w, d, h)
    for i in rng.choice(n, 40, replace=False):
        q = (pts - t[i]) @ R[i]
        inside = [np.all((q > b[i, k, 0::2]) & (q < b[i, k, 1::2]), axis=1) for k in range(len(grip.boxes) + 1)]
        first = next((k for k in range(len(grip.boxes)) if inside[k].any()), -1)
        assert c.part[i] == first
        assert c.n_collision[i] == np.any(inside[:-1], axis=0).sum()
        assert c.n_inner[i] == inside[-1].sum()  # closed inner bounds: ties have probability 0 here


def test_table_points_and_scene_from_frame(synth_root):
    from gtg_data.graspnet import GraspNetRoot
    from gtg_data.labels import table_points

    tp = table_points()
    assert tp.shape == (125 * 125 * 6, 3)
    np.testing.assert_allclose(np.unique(tp[:, 2]), [-0.05, -0.04, -0.03, -0.02, -0.01, 0.0], atol=1e-12)
    root = GraspNetRoot(synth_root)
    frame = root.scene(0).camera("realsense").frame(1)
    scene = SceneModel.from_frame(frame, root)
    assert scene.object_ids.tolist() == [int(i) for i in frame.object_ids]
    # back in the table frame the table points are the grid again and the objects stand on z >= 0
    T = np.asarray(frame.camera_pose_table)
    back = scene.table_points @ T[:3, :3].T + T[:3, 3]
    np.testing.assert_allclose(back, tp, atol=1e-6)
    z = np.concatenate(scene.object_points) @ T[2, :3] + T[2, 3]
    assert z.min() > -0.01
