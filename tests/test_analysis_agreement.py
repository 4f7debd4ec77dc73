"""The mismatch table's agreement classes on hand-made rows and a hand-made scene (gtg_data.analysis.agreement)."""

from __future__ import annotations

import numpy as np
import pytest

from gtg_data.analysis.agreement import (
    AGREEMENT_NAMES,
    agreement_classes,
    collision_bounds,
    resized_gripper,
)
from gtg_data.analysis.config import MismatchConfig
from gtg_data.grasp import GraspArray
from gtg_data.labels import SceneModel, load_gripper
from gtg_data.labels.physics import collision_and_empty

GRID = MismatchConfig().label_mu_grid
INF = np.inf

# one row per case: orig_mu, orig_collision, cls, collision, empty, mu_min, same_object, object-frame mu,
# bounds (possible, certain) of the collided-or-empty verdict, expected class with both tests, without them
ROWS = [
    (0.3, False, 2, False, False, 0.27, True, 0.27, None, "agree", "agree"),
    (0.5, True, 0, True, False, 0.40, True, 0.40, None, "agree", "agree"),
    (-1.0, False, 2, False, False, 1.10, True, 1.10, None, "beyond_label_grid", "beyond_label_grid"),
    (-1.0, False, 1, False, False, 1.50, True, 1.50, None, "agree", "agree"),
    (-1.0, True, 1, False, True, INF, True, INF, None, "agree", "agree"),  # empty is collided (-1) too
    (-1.0, True, 1, False, False, 1.50, True, 1.50, (False, False), "disagree", "disagree"),  # clearly clean
    (1.0, False, 1, False, False, INF, True, 0.95, None, "float32_contact", "disagree"),
    (0.5, False, 2, False, False, 0.80, True, 0.80, None, "disagree", "disagree"),  # contact model differs
    (1.0, False, 1, False, False, INF, False, 0.95, None, "disagree", "disagree"),  # another object assigned
    (0.4, False, 0, True, False, 0.35, True, 0.35, (True, False), "frame_dependent", "disagree"),
    (0.4, False, 0, True, False, 0.35, True, 0.35, (True, True), "disagree", "disagree"),  # deep collision
    (0.4, True, 2, False, False, 0.90, True, 0.90, (True, False), "frame_dependent", "disagree"),
    (0.4, False, 0, True, False, 0.90, True, 0.90, (True, False), "disagree", "disagree"),  # mu differs too
    (0.4, False, 0, True, False, INF, True, 0.38, (True, False), "frame_dependent", "disagree"),  # lost contact too
    (0.4, False, 0, False, True, INF, True, INF, (True, False), "frame_dependent", "disagree"),  # empty: no mu
]


def _columns():
    cols = list(zip(*ROWS))
    return {
        "orig_mu": np.array(cols[0], np.float32), "orig_collision": np.array(cols[1]), "cls": np.array(cols[2]),
        "collision": np.array(cols[3]), "empty": np.array(cols[4]), "mu_min": np.array(cols[5], np.float32),
        "same_object": np.array(cols[6]), "obj_mu": np.array(cols[7]), "bounds": cols[8],
        "with": list(cols[9]), "without": list(cols[10]),
    }


def test_agreement_classes_of_every_case():
    c = _columns()
    asked = {"bounds": [], "mu": []}

    def bad_bounds(idx):
        asked["bounds"].append(idx)
        return (np.array([c["bounds"][i][0] for i in idx]), np.array([c["bounds"][i][1] for i in idx]))

    def object_frame_mu(idx):
        asked["mu"].append(idx)
        return c["obj_mu"][idx]

    kw = dict(cls=c["cls"], collision=c["collision"], empty=c["empty"], mu_min=c["mu_min"],
              same_object=c["same_object"], label_grid=GRID)
    got = agreement_classes(c["orig_mu"], c["orig_collision"], bad_bounds=bad_bounds, object_frame_mu=object_frame_mu,
                            **kw)
    assert [AGREEMENT_NAMES[i] for i in got] == c["with"]
    # the boundary tests only see the rows that do not already agree
    differ = np.nonzero(c["orig_collision"] != (c["collision"] | c["empty"]))[0]
    np.testing.assert_array_equal(np.concatenate(asked["bounds"]), differ)
    assert all(c["with"][i] != "agree" for i in np.concatenate(asked["mu"]))
    without = agreement_classes(c["orig_mu"], c["orig_collision"], **kw)
    assert [AGREEMENT_NAMES[i] for i in without] == c["without"]


def test_a_label_beyond_the_grid_is_measured_against_the_grid_end():
    # GraspNet's label grid ends at 1.0: a grasp feasible at 1.05 can only be written -1
    kw = dict(cls=np.array([2, 2]), collision=np.zeros(2, bool), empty=np.zeros(2, bool),
              mu_min=np.array([1.05, 0.95]), same_object=np.ones(2, bool))
    got = agreement_classes(np.array([-1.0, -1.0]), np.zeros(2, bool), label_grid=GRID, **kw)
    assert [AGREEMENT_NAMES[i] for i in got] == ["beyond_label_grid", "disagree"]
    # a labeller whose grid reached 1.2 would have written 1.1 for the first
    got = agreement_classes(np.array([1.1, -1.0]), np.zeros(2, bool), label_grid=GRID + (1.1, 1.2), **kw)
    assert [AGREEMENT_NAMES[i] for i in got] == ["agree", "disagree"]


def _one_grasp_scene(extra_point):
    """One evaluator grasp at the origin (approach x, closing y, w 0.04, d 0.02) with 12 object points between
    its jaws and one more point `extra_point` (gripper = scene frame)."""
    inner = np.array([[x, y, 0.0] for x in (-0.01, 0.0, 0.01) for y in (-0.012, -0.004, 0.004, 0.012)])
    pts = np.vstack([inner, extra_point])
    scene = SceneModel([0], [np.eye(4)], [pts], voxel_size=None)
    grasps = GraspArray.from_components(np.eye(3)[None], np.zeros((1, 3)), 0.04, depths=0.02)
    return grasps, scene


@pytest.mark.parametrize("z, inside", [(0.01 - 1e-4, True), (0.01 + 1e-4, False)])
def test_collision_bounds_flag_a_point_near_a_finger_face(z, inside):
    grip = load_gripper("evaluator")
    grasps, scene = _one_grasp_scene([0.0, 0.025, z])  # in the right finger's y and x range; z at its face
    col, emp, _ = collision_and_empty(grasps, scene, grip, np.zeros(1, np.int64))
    assert bool(col[0]) is inside and not emp[0]
    possible, certain = collision_bounds(grasps, scene, grip, np.zeros(1, np.int64), bad=col, tolerance=5e-4)
    assert possible[0] and not certain[0]  # 0.1 mm from the face: undecided at 0.5 mm
    possible, certain = collision_bounds(grasps, scene, grip, np.zeros(1, np.int64), bad=col, tolerance=5e-5)
    assert possible[0] == certain[0] == inside  # decided at 0.05 mm


def test_collision_bounds_of_the_empty_rule():
    grip = load_gripper("evaluator")
    # 11 inner points, two of them 0.1 mm inside the inner region's closed y faces: 9 or 11 counted
    inner = np.array([[x, y, 0.0] for x in (-0.01, 0.0, 0.01) for y in (-0.012, -0.004, 0.004, 0.012)])
    pts = np.vstack([inner[:9], [[0.0, 0.02 - 1e-4, 0.0], [0.0, -0.02 + 1e-4, 0.0]]])
    scene = SceneModel([0], [np.eye(4)], [pts], voxel_size=None)
    grasps = GraspArray.from_components(np.eye(3)[None], np.zeros((1, 3)), 0.04, depths=0.02)
    col, emp, _ = collision_and_empty(grasps, scene, grip, np.zeros(1, np.int64))
    assert not col[0] and not emp[0]
    possible, certain = collision_bounds(grasps, scene, grip, np.zeros(1, np.int64), bad=col | emp, tolerance=5e-4)
    assert possible[0] and not certain[0]  # shrunk, the two edge points leave: 9 < 10 -> empty is possible


def test_resized_gripper_moves_every_face():
    grip = load_gripper("evaluator")
    w, d, h = [0.05], [0.03], [0.02]
    b0, b1 = grip.all_bounds(w, d, h), resized_gripper(grip, 1e-3).all_bounds(w, d, h)
    np.testing.assert_allclose(b1[..., 0::2], b0[..., 0::2] - 1e-3)
    np.testing.assert_allclose(b1[..., 1::2], b0[..., 1::2] + 1e-3)
    shrunk = resized_gripper(grip, -1e-3, inner_delta=2e-3)
    np.testing.assert_allclose(shrunk.all_bounds(w, d, h)[:, -1, 1::2], b0[:, -1, 1::2] + 2e-3)
    assert shrunk.workspace_margin == pytest.approx(grip.workspace_margin - 1e-3)


def test_config_checks_the_label_grid_and_the_tolerance():
    assert MismatchConfig().label_mu_grid[-1] == 1.0 and len(GRID) == 10
    with pytest.raises(ValueError, match="label_mu_grid"):
        MismatchConfig(label_mu_grid=(0.5, 0.2))
    with pytest.raises(ValueError, match="pose_tolerance"):
        MismatchConfig(pose_tolerance=-1e-3)


def test_collision_bounds_count_the_workspace_box_of_every_frame():
    """The evaluator's workspace box is the object's AABB + margin in each frame's camera axes: a point outside
    it here is counted in other frames, a point within the margin of the object in every frame."""
    import dataclasses

    from gtg_data.analysis.agreement import _view_independent_points

    grip = dataclasses.replace(load_gripper("evaluator"), workspace_margin=0.005)
    inner = np.array([[x, y, 0.0] for x in (-0.01, 0.0, 0.01) for y in (-0.012, -0.004, 0.004, 0.012)])
    far = np.array([[0.0, 0.025, 0.0]])  # in the right finger, 13 mm from the object: outside its box + 5 mm
    scene = SceneModel([0, 1], [np.eye(4), np.eye(4)], [inner, far], voxel_size=None)
    grasps = GraspArray.from_components(np.eye(3)[None], np.zeros((1, 3)), 0.04, depths=0.02)
    k = np.zeros(1, np.int64)
    col, emp, _ = collision_and_empty(grasps, scene, grip, k)
    assert not col[0] and not emp[0]  # this frame's workspace box leaves the finger's point out
    possible, certain = collision_bounds(grasps, scene, grip, k, bad=col | emp, tolerance=1e-5)
    assert possible[0] and not certain[0]
    core = _view_independent_points(scene, 0, 0.005)
    assert len(core.scene_points()[0]) == len(inner)  # the far point is not counted in every frame
    # with the evaluator's 5 cm margin the point is within reach of the object in every frame: decided
    grip = load_gripper("evaluator")
    col, emp, _ = collision_and_empty(grasps, scene, grip, k)
    possible, certain = collision_bounds(grasps, scene, grip, k, bad=col | emp, tolerance=1e-5)
    assert col[0] and possible[0] and certain[0]
