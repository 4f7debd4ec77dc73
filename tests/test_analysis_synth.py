"""Recomputing dense labels written by the SAME gripper reproduces them (up to GraspNet's 0.1 mu grid).

A synthesized scene gets dense labels from gtg_data.labels.dense.write_dense_labels with the evaluator
gripper; the mismatch analysis with the evaluator gripper (default label config: the SDF contacts) must then
agree: scene- or self-colliding labels collide again, clean ones do not, and the recomputed mu_min falls in
the original mu bin. The only disagreements left are the two friction grids (labels 0.1..1.0, relabel up to
1.2) and the evaluator's SDF search losing a contact on sub-micrometre rounding (the grasp stored in float32
in the camera frame), bounded here.
"""

from __future__ import annotations

import numpy as np
import pyarrow.parquet as pq
import pytest

from gtg_data import synth
from gtg_data.analysis import MismatchConfig, run_mismatch
from gtg_data.labels import dense

LABEL_GRID = tuple(round(0.1 * i, 1) for i in range(1, 11))  # GraspNet's label mu grid (graspnet.md §d.1)


@pytest.fixture(scope="module")
def dense_synth_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("synth_dense") / "root"
    ids = synth.synthesize(root, num_scenes=1, frames=1, seed=0, cameras=("kinect",), noise=False,
                           config=synth.SynthConfig(sdf_dim=32, min_objects=3, max_objects=3))
    dense.write_dense_labels(root, ids, points_per_object=5, gripper="evaluator", seed=0)
    return root, ids


def test_same_gripper_reproduces_the_labels(dense_synth_root, tmp_path):
    from gtg_data.labels.contacts import quantize_mu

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
    lost = np.isinf(df.mu_min.to_numpy()[clean])  # the SDF search lost a contact on rounding
    assert (same | lost).all()
    assert same.mean() >= 0.97
    assert (df.cls.to_numpy()[clean][same] == 2).all()  # mu <= 1.0 < mu_max = 1.2: all feasible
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
    assert invalid_feasible == int(((nofc.mu_min > 1.0) & (nofc.mu_min <= 1.2 * (1 + 1e-9))).sum())
