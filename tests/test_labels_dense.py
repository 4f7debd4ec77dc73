"""Dense GraspNet-format labels: shapes, meaning (recomputed with relabel) and the writer on a synthesized root."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
import trimesh

from gtg_data.grasp import GraspArray
from gtg_data.graspnet.approach_views import dense_to_grasps, label_angles, label_depths
from gtg_data.labels import LabelConfig, SceneModel, load_gripper, quantize_mu, relabel
from gtg_data.labels.collision import boxes_hit_table
from gtg_data.labels.dense import DenseLabelConfig, object_dense_labels
from gtg_data.testing.scenes import box_mesh, surface_points

LABEL_GRID = tuple(round(0.1 * i, 1) for i in range(1, 11))


@pytest.fixture(scope="module")
def box_labels():
    """A box with mesh contacts (its faces are exactly flat: the SDF search finds no contact on them, quirk 8)."""
    mesh = box_mesh()
    pts = surface_points(mesh)
    return mesh, pts, object_dense_labels(mesh, pts, 3, gripper=load_gripper("evaluator"), seed=1,
                                          config=DenseLabelConfig(contacts="mesh"))


@pytest.fixture(scope="module")
def capsule_labels():
    """A capsule (curved everywhere) with the default SDF contacts, as relabel finds them."""
    mesh = trimesh.creation.capsule(height=0.05, radius=0.025, count=(24, 24))
    pts = surface_points(mesh)
    return mesh, pts, object_dense_labels(mesh, pts, 3, gripper=load_gripper("evaluator"), seed=2)


def test_dense_label_shapes_and_offsets(box_labels):
    _, _, lab = box_labels
    assert lab["points"].shape == (3, 3)
    assert lab["offsets"].shape == (3, 300, 12, 4, 3)
    assert lab["collision"].shape == (3, 300, 12, 4) and lab["collision"].dtype == bool
    assert lab["scores"].shape == (3, 300, 12, 4)
    np.testing.assert_allclose(lab["offsets"][0, 0, :, 0, 0], label_angles(), atol=1e-6)
    np.testing.assert_allclose(lab["offsets"][0, 0, 0, :, 1], label_depths(), atol=1e-6)
    w = lab["offsets"][..., 2]
    assert w.min() >= 0.01 - 1e-6 and w.max() <= 0.1 + 1e-6
    s = lab["scores"]
    allowed = np.array([-1.0, *LABEL_GRID])
    assert np.abs(np.unique(s)[:, None] - allowed).min(axis=1).max() < 1e-6
    assert (s > 0).any() and (s == -1).any()
    assert lab["collision"].any() and (~lab["collision"]).any()


@pytest.mark.parametrize("which, contacts, moved", [("box_labels", "mesh", True), ("capsule_labels", "sdf", False)])
def test_dense_label_reproduces_with_relabel(which, contacts, moved, request):
    """Exactly, in the labels' own frame (an SDF search moved into a camera frame can lose a contact on the
    float32 rounding of the moved grasp: test_dense_sdf_labels_in_a_camera_frame)."""
    mesh, pts, lab = request.getfixturevalue(which)
    pose = np.eye(4)
    if moved:
        pose[:3, 3] = (0.1, -0.05, 0.5)
    scene = SceneModel([0], [pose], [pts], meshes=[mesh], table_to_camera=None)
    ok = np.argwhere(~lab["collision"] & (lab["scores"] > 0))
    assert len(ok) > 50
    rng = np.random.default_rng(0)
    pick = ok[rng.choice(len(ok), 200, replace=False)]
    g = dense_to_grasps(lab["points"], lab["offsets"], lab["scores"], pose=pose, point_idx=pick[:, 0],
                        view_idx=pick[:, 1], angle_idx=pick[:, 2], depth_idx=pick[:, 3], object_id=0)
    r = relabel(GraspArray(g), scene, LabelConfig(max_width=None, contacts=contacts))
    assert not r.collision.any()
    mu = lab["scores"][tuple(pick.T)]
    live = ~r.empty
    assert live.sum() > 20
    np.testing.assert_allclose(quantize_mu(r.mu_min[live].astype(np.float64), LABEL_GRID), mu[live], atol=1e-6)
    # a label marked as self-colliding is a collision for relabel as well
    bad = np.argwhere(lab["collision"])[:100]
    gb = dense_to_grasps(lab["points"], lab["offsets"], lab["scores"], pose=pose, point_idx=bad[:, 0],
                        view_idx=bad[:, 1], angle_idx=bad[:, 2], depth_idx=bad[:, 3], object_id=0)
    assert relabel(GraspArray(gb), scene, LabelConfig(max_width=None, contacts=contacts)).collision.all()


def test_dense_sdf_labels_in_a_camera_frame(capsule_labels):
    mesh, pts, lab = capsule_labels
    pose = np.eye(4)
    pose[:3, :3] = trimesh.transformations.rotation_matrix(0.7, [0.3, 0.5, 0.8])[:3, :3]
    pose[:3, 3] = (0.1, -0.05, 0.5)
    scene = SceneModel([0], [pose], [pts], meshes=[mesh], table_to_camera=None)
    ok = np.argwhere(~lab["collision"] & (lab["scores"] > 0))
    g = dense_to_grasps(lab["points"], lab["offsets"], lab["scores"], pose=pose, point_idx=ok[:, 0],
                        view_idx=ok[:, 1], angle_idx=ok[:, 2], depth_idx=ok[:, 3], object_id=0)
    r = relabel(GraspArray(g), scene, LabelConfig(max_width=None))
    q = quantize_mu(r.mu_min.astype(np.float64), LABEL_GRID)
    same = np.abs(q - lab["scores"][tuple(ok.T)]) < 1e-6
    assert (same | np.isinf(r.mu_min)).all()  # a difference is a lost contact, never another friction
    assert same.mean() >= 0.9  # ~5 % here: the flat facets make the SDF exactly linear (quirk 8)


def test_boxes_hit_table_exact_slab():
    R = np.eye(3)[None].repeat(3, axis=0)
    t = np.array([[0, 0, 0.02], [0, 0, 0.004], [0.7, 0, 0.0]])
    b = np.array([[-0.01, 0.01, -0.01, 0.01, -0.005, 0.005]] * 3)[:, None, :]
    hit = boxes_hit_table(R, t, b, np.eye(4))
    assert hit[:, 0].tolist() == [False, True, False]


def test_write_dense_labels_on_synth_root(synth_root, tmp_path):
    from gtg_data.graspnet import GraspNetRoot
    from gtg_data.labels.dense import write_dense_labels

    root = tmp_path / "root"
    shutil.copytree(synth_root, root)
    written = write_dense_labels(root, [0], points_per_object=1, config=DenseLabelConfig())
    groot = GraspNetRoot(root)
    assert len(written) == len(groot.model_ids) + 1
    gl = groot.grasp_label(groot.model_ids[0])
    assert gl.points.shape == (1, 3) and gl.offsets.shape == (1, 300, 12, 4, 3)
    scene = groot.scene(0)
    for pos in range(len(scene.object_ids)):
        m = scene.collision_label(pos)
        assert m.shape == (1, 300, 12, 4) and m.dtype == bool
    assert any(scene.collision_label(p).any() for p in range(len(scene.object_ids)))  # table hits exist
    # idempotent: a rerun writes nothing and leaves the files as they are
    before = gl.path.read_bytes()
    assert write_dense_labels(root, [0], points_per_object=1) == []
    assert gl.path.read_bytes() == before
