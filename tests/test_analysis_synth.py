"""Recomputing dense labels written by the SAME gripper reproduces them: the mismatch of a synthesized root is empty.

A synthesized scene gets dense labels from gtg_data.labels.dense.write_dense_labels with the evaluator
gripper (SDF contacts, the evaluator's point test in frame 0); the mismatch analysis with the evaluator gripper
must then put every row in an agreement class other than `disagree` (gtg_data.analysis.agreement): the same
collision verdict and mu bin, or one of the documented boundary classes (label grid end at mu 1.0, a contact
search flipping on the float32 camera round trip, a collision verdict within GraspNet's pose rounding in
another frame).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pyarrow.parquet as pq
import pytest

from gtg_data import synth
from gtg_data.analysis import MismatchConfig, run_mismatch
from gtg_data.labels import dense
from gtg_data.labels.contacts import quantize_mu

LABEL_GRID = tuple(round(0.1 * i, 1) for i in range(1, 11))  # GraspNet's label mu grid (graspnet.md §d.1)


@pytest.fixture(scope="module")
def dense_synth_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("synth_dense") / "root"
    ids = synth.synthesize(root, num_scenes=1, frames=2, seed=0, cameras=("kinect",), noise=False,
                           config=synth.SynthConfig(sdf_dim=32, min_objects=3, max_objects=3))
    dense.write_dense_labels(root, ids, points_per_object=5, gripper="evaluator", seed=0)
    return root, ids


def test_same_gripper_reproduces_the_labels(dense_synth_root, tmp_path):
    root, ids = dense_synth_root
    cfg = MismatchConfig(sample=0, sampling="valid", seed=0)  # every originally valid entry
    summary = run_mismatch(root, ids, tmp_path / "out", gripper="evaluator", config=cfg, workers=None)
    df = pq.read_table(tmp_path / "out" / "mismatch.parquet").to_pandas()
    assert len(df) == summary["grasps"] >= 50 and df.orig_valid.all() and summary["skipped"] == []
    scene_coll, self_coll = df.orig_collision.to_numpy(), df.orig_self_collision.to_numpy()
    collision, empty = df.collision.to_numpy(), df["empty"].to_numpy()
    # the writer's object-level flag is the evaluator gripper against the object's own voxelised points
    assert collision[self_coll].all()
    clean = ~scene_coll & ~self_coll
    assert clean.sum() >= 20
    assert not collision[clean].any()
    assert not empty[clean].any()  # the writer's scene mask holds the empty rule too
    mu_q = quantize_mu(df.mu_min.to_numpy()[clean], LABEL_GRID)
    same = np.abs(mu_q - df.orig_mu.to_numpy()[clean]) < 1e-6
    assert same.mean() >= 0.97
    assert (df.cls.to_numpy()[clean][same] == 2).all()  # mu <= 1.0 < mu_max = 1.2: all feasible
    # frame 0 is the labels' own frame: the only rows off are contact searches flipping on float32 rounding
    agreement = df.agreement.to_numpy()
    assert set(agreement) <= {"agree", "float32_contact"}
    np.testing.assert_array_equal(agreement[clean] == "agree", same)
    _check_float32_rows(root, df[df.agreement == "float32_contact"])
    ov = summary["originally_valid"]
    assert ov["self_collision_flag"] == self_coll.sum() == ov["self_collision_flag_recomputed_colliding"]


def test_same_gripper_scene_collisions_agree(dense_synth_root, tmp_path):
    root, ids = dense_synth_root
    cfg = MismatchConfig(sample=600, sampling="stratified", valid_fraction=0.0, seed=1)
    summary = run_mismatch(root, ids, tmp_path / "out", gripper="evaluator", config=cfg, workers=None)
    df = pq.read_table(tmp_path / "out" / "mismatch.parquet").to_pandas()
    coll = df[df.orig_collision]
    assert len(coll) >= 50
    # the writer's scene mask is the evaluator's own point test (table lattice, workspace box, empty rule)
    assert (coll.collision | coll["empty"]).all()
    # originally no force closure and clean: recomputed mu_min beyond the label grid's 1.0 (the grids differ)
    nofc = df[(df.orig_mu <= 0) & ~df.orig_collision & ~df.orig_self_collision]
    assert len(nofc) >= 1 and not (nofc.collision | nofc["empty"]).any()
    assert (nofc.mu_min > 1.0).all()
    # the invalid row of the confusion matrix: feasible only where mu_min lies between the grids' ends
    invalid_feasible = summary["confusion"]["counts"][0][2]
    beyond = (nofc.mu_min > 1.0) & (nofc.mu_min <= 1.2 * (1 + 1e-9))
    assert invalid_feasible == int(beyond.sum())
    # the dense format cannot write mu in (1.0, 1.2] other than -1: its own class, not a disagreement
    assert (nofc.agreement[beyond] == "beyond_label_grid").all() and (nofc.agreement[~beyond] == "agree").all()
    assert summary["agreement"]["counts"]["beyond_label_grid"] == int(beyond.sum())
    assert summary["agreement"]["disagree"] == 0


def test_mismatch_of_a_synthesized_root_is_empty(dense_synth_root, tmp_path):
    """Both frames, both strata: no row disagrees; what is not `agree` is one of the boundary classes."""
    root, ids = dense_synth_root
    cfg = MismatchConfig(sample=2000, sampling="stratified", valid_fraction=0.5, seed=2)
    summary = run_mismatch(root, ids, tmp_path / "out", gripper="evaluator", frames=(0, 1), config=cfg, workers=None)
    df = pq.read_table(tmp_path / "out" / "mismatch.parquet").to_pandas()
    counts = summary["agreement"]["counts"]
    assert len(df) == summary["grasps"] == 4000 and sum(counts.values()) == len(df)
    assert summary["agreement"]["disagree"] == 0 and counts["disagree"] == 0
    assert df.agreement.value_counts().to_dict() == {k: v for k, v in counts.items() if v}
    assert counts["agree"] >= 0.99 * len(df)
    # pose rounding separates frames only: the labels' frame 0 decides every collision exactly as they did
    assert (df.frame[df.agreement == "frame_dependent"] == 1).all()
    off = df[df.agreement == "frame_dependent"]
    assert (off.orig_collision != (off.collision | off["empty"])).all()
    _check_float32_rows(root, df[df.agreement == "float32_contact"])
    beyond = df[df.agreement == "beyond_label_grid"]
    assert ((beyond.orig_mu == -1) & (beyond.mu_min > 1.0) & (beyond.cls == 2)).all()
    # without the pose tolerance exactly those rows disagree: the class names them, it does not hide others
    strict = run_mismatch(root, ids, tmp_path / "strict", gripper="evaluator", frames=(1,),
                          config=dataclasses.replace(cfg, pose_tolerance=0.0), workers=None)["agreement"]["counts"]
    assert strict["disagree"] == counts["frame_dependent"] and strict["frame_dependent"] == 0


def _check_float32_rows(root, rows):
    """float32_contact rows: the label is clean in both, the recomputed mu bin differs, and the camera-frame
    grasp that was relabelled is the object-frame grasp to float32 precision (< 1e-6 m at the contact line)."""
    from gtg_data.analysis.expand import expand_entries
    from gtg_data.graspnet import GraspNetRoot

    if len(rows) == 0:
        return
    assert not (rows.orig_collision | rows.collision | rows["empty"]).any()
    mu_q = quantize_mu(rows.mu_min.to_numpy(), LABEL_GRID)
    assert (np.abs(mu_q - np.where(rows.orig_mu > 0, rows.orig_mu, -1)) > 1e-6).all()
    groot = GraspNetRoot(root)
    for (oid, fid), part in rows.groupby(["object_id", "frame"]):
        lab = groot.grasp_label(int(oid))
        entries = tuple(part[k].to_numpy() for k in ("point", "view", "angle", "depth"))
        g_obj = expand_entries(lab.points, lab.offsets, lab.scores, object_id=int(oid), entries=entries)
        T = np.asarray(groot.scene(0).camera("kinect").frame(int(fid)).object_poses[int(oid)], np.float64)
        g_cam = g_obj.transformed(T)
        c_obj = g_obj.translations + g_obj.depths[:, None] * g_obj.rotations[:, :, 0]
        c_cam = g_cam.translations.astype(np.float64) + g_cam.depths[:, None] * g_cam.rotations[:, :, 0]
        back = (c_cam - T[:3, 3]) @ T[:3, :3]
        assert np.abs(back - c_obj).max() < 1e-6
