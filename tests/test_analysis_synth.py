"""Recomputing dense labels written by the SAME gripper reproduces them (up to GraspNet's 0.1 mu grid).

A synthesized scene gets dense labels from gtg_data.labels.dense.write_dense_labels with the evaluator
gripper; the mismatch analysis with the evaluator gripper must then agree: scene- or self-colliding
labels collide again, clean ones do not, and the recomputed mu_min falls in the original mu bin.
"""

from __future__ import annotations

import numpy as np
import pyarrow.parquet as pq
import pytest

from gtg_data.analysis import MismatchConfig, run_mismatch
from gtg_data.labels import LabelConfig

LABEL_GRID = tuple(round(0.1 * i, 1) for i in range(1, 11))  # GraspNet's label mu grid (graspnet.md §d.1)


@pytest.fixture(scope="module")
def dense_synth_root(tmp_path_factory):
    synth = pytest.importorskip("gtg_data.synth")
    dense = pytest.importorskip("gtg_data.labels.dense")
    root = tmp_path_factory.mktemp("synth_dense") / "root"
    ids = synth.synthesize(root, num_scenes=1, frames=1, seed=0, cameras=("kinect",), noise=False,
                           config=synth.SynthConfig(sdf_dim=32, min_objects=3, max_objects=3))
    dense.write_dense_labels(root, ids, points_per_object=5, gripper="evaluator", seed=0)
    return root, ids


def test_same_gripper_reproduces_the_labels(dense_synth_root, tmp_path):
    from gtg_data.labels.contacts import quantize_mu

    root, ids = dense_synth_root
    cfg = MismatchConfig(sample=0, sampling="valid", seed=0)  # every originally valid entry
    # the dense labels are computed with the mesh contact model: compare like with like
    summary = run_mismatch(root, ids, tmp_path / "out", gripper="evaluator", config=cfg, workers=None,
                           label_config=LabelConfig(contacts="mesh"))
    df = pq.read_table(tmp_path / "out" / "mismatch.parquet").to_pandas()
    assert len(df) == summary["grasps"] >= 50 and df.orig_valid.all() and summary["skipped"] == []
    scene_coll, self_coll = df.orig_collision.to_numpy(), df.orig_self_collision.to_numpy()
    collision, empty = df.collision.to_numpy(), df["empty"].to_numpy()
    # the writer's object-level flag is the evaluator gripper against the object's own voxelised points
    assert collision[self_coll].all()
    clean = ~scene_coll & ~self_coll
    assert clean.sum() >= 20
    assert not collision[clean].any()
    ok = clean & ~empty
    assert ok.sum() >= 0.9 * clean.sum()
    mu_q = quantize_mu(df.mu_min.to_numpy()[ok], LABEL_GRID)
    np.testing.assert_allclose(mu_q, df.orig_mu.to_numpy()[ok], atol=1e-6)
    assert (df.cls.to_numpy()[ok] == 2).all()  # mu <= 1.0 < mu_max = 1.2: all feasible
    ov = summary["originally_valid"]
    assert ov["self_collision_flag"] == self_coll.sum() == ov["self_collision_flag_recomputed_colliding"]


def test_same_gripper_scene_collisions_agree(dense_synth_root, tmp_path):
    root, ids = dense_synth_root
    cfg = MismatchConfig(sample=600, sampling="stratified", valid_fraction=0.0, seed=1)
    run_mismatch(root, ids, tmp_path / "out", gripper="evaluator", config=cfg, workers=None,
                 label_config=LabelConfig(contacts="mesh"))
    df = pq.read_table(tmp_path / "out" / "mismatch.parquet").to_pandas()
    coll = df[df.orig_collision]
    assert len(coll) >= 50
    # the writer tests the table slab exactly, the evaluator its 8 mm point lattice: (almost) all agree
    assert coll.collision.mean() >= 0.95
    # originally no force closure and clean: recomputed mu_min beyond the label grid's 1.0
    nofc = df[(df.orig_mu <= 0) & ~df.orig_collision & ~df.orig_self_collision & ~df.collision & ~df["empty"]]
    assert (nofc.mu_min > 1.0).all()
