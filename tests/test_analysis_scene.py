"""Mismatch analysis end to end on a HAND-BUILT two-box GraspNet root (gtg_data.testing.roots describes the
scene: a "hit" grasp whose wrist stem enters box B, and a "clear" grasp that passes over it)."""

from __future__ import annotations

import json

import numpy as np
import pyarrow.parquet as pq
import pytest

from gtg_data.analysis import MismatchConfig, run_mismatch
from gtg_data.analysis.table import COLUMNS
from gtg_data.errors import GraspNetFormatError, SchemaError
from gtg_data.labels import LabelConfig
from gtg_data.testing.images import read_png, saturated
from gtg_data.testing.roots import ANGLE, DEPTH, POINT_CLEAR, POINT_HIT, VIEW, build_root


def _designed(table):
    df = table.to_pandas()
    return df[(df.object_id == 0) & (df.view == VIEW) & (df.angle == ANGLE) & (df.depth == DEPTH)].set_index("point")


@pytest.fixture(scope="module")
def two_box_root(tmp_path_factory):
    return build_root(tmp_path_factory.mktemp("two_box"), frames=(0, 1))


def test_full_body_finds_the_stem_collision(two_box_root, tmp_path):
    cfg = MismatchConfig(sample=0, sampling="valid")
    results = {}
    for grip in ("evaluator", "full_body"):
        out = tmp_path / grip
        # the boxes' faces are exactly flat: on their SDF the evaluator's contact search finds no contact
        # (quirk §c.8.8), so this gripper test uses the ray-cast contacts
        summary = run_mismatch(two_box_root, [0], out, frames=[0, 1], gripper=grip, config=cfg, workers=None,
                               label_config=LabelConfig(contacts="mesh"))
        results[grip] = (summary, _designed(pq.read_table(out / "mismatch.parquet")))
    s_eval, d_eval = results["evaluator"]
    s_full, d_full = results["full_body"]
    for d in (d_eval, d_full):
        assert sorted(d.index.unique()) == [POINT_HIT, POINT_CLEAR]
        assert len(d) == 4  # 2 grasps x 2 frames
        assert d.orig_valid.all() and np.allclose(d.orig_mu, 0.1)
    # evaluator gripper: both feasible, nothing collides
    assert (d_eval.cls == 2).all() and not d_eval.collision.any() and (d_eval.part == "").all()
    # full body: the low grasp's stem enters B in every frame; the high one stays feasible
    hit, clear = d_full.loc[[POINT_HIT]], d_full.loc[[POINT_CLEAR]]
    assert hit.collision.all() and (hit.cls == 0).all() and (hit.score == -1).all()
    assert (hit.part == "stem").all() and (hit.part_index == 3).all()
    assert (clear.cls == 2).all() and not clear.collision.any()
    # feasible scores agree between the grippers (same physics where nothing collides)
    np.testing.assert_allclose(d_eval.loc[[POINT_CLEAR]].score.to_numpy(), clear.score.to_numpy(), atol=1e-6)
    # the summary says the same
    assert s_eval["originally_valid"]["colliding"] == 0
    ov = s_full["originally_valid"]
    assert ov["grasps"] == 4 and ov["colliding"] == 2 and ov["share_colliding"] == pytest.approx(0.5)
    assert ov["colliding_by_part"] == {"stem": 2}
    assert s_full["confusion"]["counts"] == [[0, 0, 0], [2, 0, 2]]
    assert s_full["per_object"]["0"]["orig_valid_collision"] == 2
    assert s_full["gripper"]["parts"] == ["left_finger", "right_finger", "palm", "stem"]


def test_outputs_and_columns(two_box_root, tmp_path):
    out = tmp_path / "out"
    cfg = MismatchConfig(sample=40, sampling="stratified", valid_fraction=0.5, seed=3)
    summary = run_mismatch(two_box_root, [0], out, frames=[0], gripper="full_body", config=cfg, workers=None)
    for name in ("mismatch.png", "label_histogram.png"):  # the 40 grasps drawn: coloured cells / bars
        img = read_png(out / name)
        assert img.shape[1] == 768 and saturated(img) > 200, name
    assert not (out / "parts").exists()
    t = pq.read_table(out / "mismatch.parquet")
    assert tuple(t.column_names) == COLUMNS
    # only 2 valid entries exist: both taken, the rest of the 40 from invalid entries
    assert t.num_rows == 40 and int(np.sum(t.column("orig_valid").to_numpy())) == 2
    on_disk = json.loads((out / "summary.json").read_text())
    assert on_disk["grasps"] == 40 == summary["table_rows"]
    assert sum(map(sum, on_disk["confusion"]["counts"])) == 40
    assert on_disk["config"]["sample"] == 40 and on_disk["skipped"] == []
    # the same seed draws the same entries
    run_mismatch(two_box_root, [0], tmp_path / "again", frames=[0], gripper="full_body", config=cfg, workers=None)
    t2 = pq.read_table(tmp_path / "again" / "mismatch.parquet")
    for col in ("object_id", "point", "view", "angle", "depth", "cls"):
        np.testing.assert_array_equal(t.column(col).to_numpy(), t2.column(col).to_numpy())


def test_missing_label_file_is_skipped(tmp_path):
    root = build_root(tmp_path, missing_label_for=1)
    summary = run_mismatch(root, [0], tmp_path / "out", gripper="evaluator",
                           config=MismatchConfig(sample=0, sampling="valid"), workers=None)
    assert [s["object_id"] for s in summary["skipped"]] == [1]
    assert "001_labels.npz" in summary["skipped"][0]["reason"]
    assert summary["grasps"] == 2


def test_bad_label_shape_is_a_format_error(tmp_path):
    root = build_root(tmp_path, bad_scores_shape=True)
    with pytest.raises(GraspNetFormatError, match=r"001_labels.npz.*\(2, 299, 12, 4\)"):
        run_mismatch(root, [0], tmp_path / "out", gripper="evaluator", config=MismatchConfig(sample=10), workers=None)


def test_bad_gripper_file_is_a_schema_error(two_box_root, tmp_path):
    bad = tmp_path / "bad_gripper.toml"
    bad.write_text('format_version = 1\nname = "broken"\n')
    with pytest.raises(SchemaError, match="bad_gripper.toml"):
        run_mismatch(two_box_root, [0], tmp_path / "out", gripper=str(bad), workers=None)


def test_missing_frame_is_named(two_box_root, tmp_path):
    with pytest.raises(ValueError, match=r"frame\(s\) \[7\]"):
        run_mismatch(two_box_root, [0], tmp_path / "out", frames=[7], gripper="evaluator", workers=None)
