"""GraspNet AP evaluator: AP maths, NMS as used, top-k cuts, protocol on a hand-made scene, dump validation."""

from __future__ import annotations

import numpy as np
import pytest

from gtg_data.candidates.nms import grasp_nms
from gtg_data.errors import DumpFormatError
from gtg_data.evaluation import (
    EvalConfig,
    ap_summary,
    cut_top_k,
    evaluate_frame,
    precision_matrix,
    read_dump_file,
    top_per_group,
)
from gtg_data.grasp import GraspArray
from gtg_data.testing.scenes import box_on_table_scene, grasp_rotation, grasps

MU = (0.2, 0.4, 0.6, 0.8, 1.0, 1.2)
MESH = EvalConfig(contacts="mesh")  # flat box faces: the SDF contact search finds none there (quirk §c.8.8)
DOWN = (0, 0, -1)
TOP = 0.101



# ---------------------------------------------------------------- AP maths


def test_precision_matrix_by_hand():
    # ranking (by confidence) with friction scores 0.2, -1, 0.6, 1.2
    P = precision_matrix([0.2, -1.0, 0.6, 1.2], MU, top_k=50)
    assert P.shape == (50, 6)
    # k = 1: only mu >= 0.2 -> every column 1
    np.testing.assert_allclose(P[0], [1, 1, 1, 1, 1, 1])
    # k = 2: the -1 grasp fails everywhere -> 1/2
    np.testing.assert_allclose(P[1], [0.5] * 6)
    # k = 3: mu = 0.2, 0.4 count one; 0.6.. count two
    np.testing.assert_allclose(P[2], [1 / 3, 1 / 3, 2 / 3, 2 / 3, 2 / 3, 2 / 3])
    # k = 4: 1.2 counts only in the last column
    np.testing.assert_allclose(P[3], [1 / 4, 1 / 4, 2 / 4, 2 / 4, 2 / 4, 3 / 4])
    # k = 50: denominator stays k although only 4 grasps exist
    np.testing.assert_allclose(P[49], [1 / 50, 1 / 50, 2 / 50, 2 / 50, 2 / 50, 3 / 50])
    s = ap_summary(P, MU)
    assert s["ap"] == pytest.approx(P.mean())
    hits = np.array([1, 1, 1] + [1] * 47)  # column mu=0.4: cumulative hits 1,1,1,1,...
    assert s["ap_0.4"] == pytest.approx(np.mean(hits / np.arange(1, 51)))
    assert s["ap_0.8"] == pytest.approx(np.mean(np.r_[1, 1, 2, 2, [2] * 46] / np.arange(1, 51)))


def test_precision_matrix_empty_and_full():
    assert np.all(precision_matrix([], MU) == 0)
    assert np.all(precision_matrix([0.2] * 60, MU) == 1)


# ---------------------------------------------------------------- NMS as the evaluator uses it


def _pose_rows(ts, Rs, scores):
    return GraspArray.from_components(np.stack(Rs), np.array(ts), 0.05, depths=0.02, heights=0.02, scores=np.array(scores)).array


def test_nms_thresholds_are_strict_and_order_descending():
    eye = np.eye(3)
    def rz(deg):
        return grasp_rotation((1, 0, 0), (0, np.cos(np.deg2rad(deg)), np.sin(np.deg2rad(deg))))
    a = _pose_rows(
        [(0, 0, 0), (0.029, 0, 0), (0.2, 0, 0), (0.2, 0.031, 0), (0.5, 0, 0), (0.5, 0, 0), (0.9, 0, 0), (0.9, 0, 0)],
        [eye, eye, eye, eye, eye, rz(29.0), eye, rz(180.0)],
        [0.9, 0.95, 0.5, 0.6, 0.3, 0.2, 0.8, 0.1],
    )
    keep = grasp_nms(a, 0.03, np.deg2rad(30))
    # 2.9 cm apart -> suppressed (higher score wins); 3.1 cm -> both; 29 deg -> suppressed; 180 deg -> kept
    assert keep.tolist() == [1, 6, 3, 2, 4, 7]
    assert np.all(np.diff(a[keep, 0]) <= 0)


def test_top_per_group_and_ties():
    groups = np.array([0, 0, 0, 1, 1, 0])
    scores = np.array([0.1, 0.9, 0.5, 0.3, 0.7, 0.8])
    assert top_per_group(groups, scores, 2).tolist() == [1, 5, 4, 3]
    s = np.array([0.9, 0.5, 0.5, 0.5, 0.1])
    assert cut_top_k(s, 2, keep_ties=True).tolist() == [0, 1, 2, 3]
    assert cut_top_k(s, 2, keep_ties=False).tolist() == [0, 1]
    assert cut_top_k(s, 10, keep_ties=True).tolist() == [0, 1, 2, 3, 4]


# ---------------------------------------------------------------- protocol on a hand-made scene


def test_evaluate_frame_by_hand():
    scene = box_on_table_scene()
    th = np.deg2rad(35)
    g = grasps([
        (DOWN, (1, 0, 0), (0, 0, TOP), 0.06, 0.02),                          # mu ~0 -> 0.2
        (DOWN, (1, 0, 0), (0, 0.035, TOP - 0.025), 0.06, 0.02),              # palm collision -> -1
        (DOWN, (np.cos(th), np.sin(th), 0), (0.0, 0.0, TOP), 0.1, 0.02),     # tan 35 = 0.70 -> 0.8
        (DOWN, (1, 0, 0), (0, 0, 0.3), 0.06, 0.02),                          # empty -> -1
    ])
    # confidences 1.0 > 0.83 > 0.67 > 0.5; rows 0 and 2 share a translation but differ by 35 deg (> 30)
    res = evaluate_frame(g, scene, MESH)
    assert res.num_input == 4 and res.num_after_nms == 4 and res.num_evaluated == 4
    np.testing.assert_allclose(res.mu_scores, [0.2, -1, 0.8, -1])
    assert res.num_collision == 1 and res.num_empty == 1
    expected = precision_matrix([0.2, -1, 0.8, -1], MU)
    np.testing.assert_allclose(res.precision, expected)
    assert res.summary["ap_0.4"] == pytest.approx(np.mean(1 / np.arange(1, 51)))
    # quirk 2 off: the failures leave the ranking
    res2 = evaluate_frame(g, scene, EvalConfig(collided_in_ranking=False, contacts="mesh"))
    np.testing.assert_allclose(res2.precision, precision_matrix([0.2, 0.8], MU))
    # quirk 7 off: jaws close at the grasp point, on the box top edge plane -> still found on the faces
    assert set(res.to_dict()) >= {"ap", "ap_0.8", "ap_0.4", "precision", "mu_scores", "warnings"}


def test_evaluate_frame_nms_and_top10_per_object():
    scene = box_on_table_scene()
    # 12 identical good grasps -> NMS keeps one
    g = grasps([(DOWN, (1, 0, 0), (0, 0, TOP), 0.06, 0.02)] * 12)
    res = evaluate_frame(g, scene, MESH)
    assert res.num_after_nms == 1 and res.num_evaluated == 1
    # 12 grasps spread 4 cm apart along y over the box top: NMS keeps all, top-10 per object keeps 10
    rows = [(DOWN, (1, 0, 0), (0, y, TOP), 0.06, 0.02) for y in np.linspace(-0.5, 0.5, 12)]
    res = evaluate_frame(grasps(rows), scene, MESH)
    assert res.num_after_nms == 12 and res.num_evaluated == 10


def test_empty_frame_scores_zero_with_warning(caplog):
    res = evaluate_frame(GraspArray.empty(), box_on_table_scene())
    assert res.summary["ap"] == 0 and res.warnings and "no grasps" in res.warnings[0]
    with pytest.raises(ValueError, match="no grasps"):
        evaluate_frame(GraspArray.empty(), box_on_table_scene(), EvalConfig(empty_frame="error"))


# ---------------------------------------------------------------- dump validation


def _good(n=3):
    return grasps([(DOWN, (1, 0, 0), (0, 0.05 * i, TOP), 0.06, 0.02) for i in range(n)]).array


def test_dump_validation_errors_name_file_and_row(tmp_path):
    p = tmp_path / "0000.npy"
    np.save(p, _good())
    g, w = read_dump_file(p, [5])
    assert len(g) == 3 and w == []
    cases = {
        "shape": (np.zeros((3, 16), np.float32), r"shape \(N, 17\)"),
        "dtype": (np.zeros((3, 17), np.int64), "floating dtype"),
    }
    for arr, msg in cases.values():
        np.save(p, arr)
        with pytest.raises(DumpFormatError, match=msg):
            read_dump_file(p, [5])
    a = _good()
    a[1, 5] = np.nan
    np.save(p, a)
    with pytest.raises(DumpFormatError, match=r"0000.npy, row 1: NaN"):
        read_dump_file(p, [5])
    a = _good()
    a[2, 4:13] *= 1.5
    np.save(p, a)
    with pytest.raises(DumpFormatError, match=r"row 2: rotation .* not orthonormal"):
        read_dump_file(p, [5])
    a = _good()
    a[0, 16] = 42
    np.save(p, a)
    with pytest.raises(DumpFormatError, match=r"row 0: object id"):
        read_dump_file(p, [5])
    g, w = read_dump_file(p, [5], on_invalid="skip")
    assert len(g) == 2 and "skipped 1 row" in w[0]
    np.save(p, np.array([{"a": 1}], dtype=object), allow_pickle=True)
    with pytest.raises(DumpFormatError, match="pickle"):
        read_dump_file(p, [5])
    with pytest.raises(DumpFormatError, match="missing"):
        read_dump_file(tmp_path / "nope.npy", [5])


def test_ties_that_decide_the_evaluated_set_are_reported():
    scene = box_on_table_scene()
    rows = [(DOWN, (1, 0, 0), (0, 0, TOP), 0.06, 0.02), (DOWN, (1, 0, 0), (0, 0.01, TOP), 0.06, 0.02),
            (DOWN, (1, 0, 0), (0, 0.3, TOP), 0.06, 0.02)]
    assert evaluate_frame(grasps(rows), scene, MESH).warnings == []  # distinct confidences
    a = grasps(rows).array.copy()
    a[:, 0] = 0.5  # NMS keeps whichever of the first two comes first: graspnetAPI's std::sort decides
    res = evaluate_frame(GraspArray(a), scene, MESH)
    assert any("decide which grasps are evaluated: 2 grasp(s)" in w for w in res.warnings)
    assert any("2 of the top-50 evaluated grasps share their confidence" in w for w in res.warnings)
    a[2, 0] = 0.9  # the far grasp alone on top, the tie stays between the NMS neighbours
    res = evaluate_frame(GraspArray(a), scene, MESH)
    assert any("2 grasp(s)" in w for w in res.warnings) and res.num_evaluated == 2


def test_dump_checked_in_blocks_reports_the_same_rows(tmp_path, monkeypatch):
    import gtg_data.evaluation.dump as dump_mod

    p = tmp_path / "0000.npy"
    a = np.tile(_good(1), (10, 1))
    a[[2, 7], 1] = -0.01
    a[8, 5] = np.nan
    np.save(p, a)
    whole = read_dump_file(p, [5], on_invalid="skip")
    monkeypatch.setattr(dump_mod, "_BLOCK", 3)
    blocks = read_dump_file(p, [5], on_invalid="skip")
    assert np.array_equal(whole[0].array, blocks[0].array) and len(blocks[0]) == 7
    assert whole[1] == blocks[1] and "skipped 2 row(s) (first row 2): width (column 1) is negative" in blocks[1][1]
    with pytest.raises(DumpFormatError, match=r"row 2: width"):
        read_dump_file(p, [5])
    with pytest.raises(DumpFormatError, match=r"10 grasps exceed the limit of 9 per frame"):
        read_dump_file(p, [5], max_grasps=9)
