"""Pure parts of the mismatch analysis on hand-made arrays: sampling, expansion, counts, table, figures."""

from __future__ import annotations

import numpy as np
import pyarrow.parquet as pq
import pytest

from gtg_data.analysis import sampling
from gtg_data.analysis.config import MismatchConfig
from gtg_data.analysis.expand import check_geometry_shapes, check_score_shapes, expand_entries
from gtg_data.analysis.figures import plot_label_histogram, plot_mismatch
from gtg_data.analysis.stats import MismatchStats, figure_x, original_row, original_score
from gtg_data.analysis.table import COLUMNS, SCHEMA, PartWriter, merge_parts, to_table
from gtg_data.errors import GraspNetFormatError
from gtg_data.graspnet.approach_views import dense_to_grasps, fibonacci_views
from gtg_data.testing.images import ink_share, read_png, saturated


def _dense(rng, num_points=3):
    scores = rng.choice([-1.0, 0.1, 0.2, 0.4, 0.7, 1.0], size=(num_points, 300, 12, 4)).astype(np.float32)
    collision = rng.random((num_points, 300, 12, 4)) < 0.3
    return scores, collision


# ---------------------------------------------------------------- sampling


def test_allocate_uniform_is_exact_and_bounded():
    rng = np.random.default_rng(0)
    counts = np.array([[10, 90], [0, 5], [300, 600]])
    out = sampling.allocate(counts, MismatchConfig(sample=200, sampling="uniform"), rng)
    assert out.sum() == 200
    assert np.all(out <= counts) and np.all(out >= 0)


def test_allocate_uniform_is_proportional_on_average():
    rng = np.random.default_rng(1)
    counts = np.array([[100, 300], [600, 0]])
    cfg = MismatchConfig(sample=100, sampling="uniform")
    mean = np.mean([sampling.allocate(counts, cfg, rng) for _ in range(400)], axis=0)
    np.testing.assert_allclose(mean, counts / counts.sum() * 100, atol=1.0)


def test_allocate_stratified_quota_and_refill():
    rng = np.random.default_rng(2)
    counts = np.array([[50, 500], [30, 500]])
    out = sampling.allocate(counts, MismatchConfig(sample=100, sampling="stratified", valid_fraction=0.5), rng)
    assert out[:, 0].sum() == 50 and out[:, 1].sum() == 50
    # only 80 valid entries exist: asking 90 % valid of 100 takes all 80 and refills with invalid ones
    out = sampling.allocate(counts, MismatchConfig(sample=100, sampling="stratified", valid_fraction=0.9), rng)
    assert out[:, 0].sum() == 80 and out[:, 1].sum() == 20
    np.testing.assert_array_equal(out[:, 0], counts[:, 0])


def test_allocate_valid_only_and_all():
    rng = np.random.default_rng(3)
    counts = np.array([[5, 50], [7, 70]])
    out = sampling.allocate(counts, MismatchConfig(sample=10, sampling="valid"), rng)
    assert out[:, 1].sum() == 0 and out[:, 0].sum() == 10
    np.testing.assert_array_equal(sampling.allocate(counts, MismatchConfig(sample=0, sampling="uniform"), rng), counts)
    np.testing.assert_array_equal(
        sampling.allocate(counts, MismatchConfig(sample=0, sampling="valid"), rng), [[5, 0], [7, 0]]
    )


def test_draw_from_mask_across_blocks(monkeypatch):
    monkeypatch.setattr(sampling, "_BLOCK_ENTRIES", 97)  # many small blocks
    rng = np.random.default_rng(4)
    mask = rng.random(5000) < 0.2
    picked = sampling._draw_from_mask(mask, 300, rng)
    assert len(picked) == 300 and len(np.unique(picked)) == 300
    assert mask[picked].all()
    assert np.all(np.diff(picked) > 0)
    everything = sampling._draw_from_mask(mask, int(mask.sum()), rng)
    np.testing.assert_array_equal(everything, np.flatnonzero(mask))
    with pytest.raises(ValueError):
        sampling._draw_from_mask(mask, int(mask.sum()) + 1, rng)


def test_draw_from_mask_is_uniform(monkeypatch):
    monkeypatch.setattr(sampling, "_BLOCK_ENTRIES", 7)
    rng = np.random.default_rng(5)
    mask = np.zeros(60, bool)
    mask[::3] = True  # 20 cells
    hits = np.zeros(60)
    for _ in range(2000):
        hits[sampling._draw_from_mask(mask, 5, rng)] += 1
    assert hits[~mask].sum() == 0
    freq = hits[mask] / 2000
    np.testing.assert_allclose(freq, 5 / 20, atol=0.04)


def test_draw_entries_strata():
    rng = np.random.default_rng(6)
    scores, collision = _dense(rng)
    p, v, a, d = sampling.draw_entries(scores, collision, k_valid=40, k_invalid=25, rng=rng)
    assert len(p) == 65
    valid = (scores[p, v, a, d] > 0) & ~collision[p, v, a, d]
    assert valid.sum() == 40
    counts = sampling.stratum_counts(scores, collision)
    assert counts.sum() == scores.size
    assert counts[0] == np.count_nonzero((scores > 0) & ~collision)


def test_scene_rng_depends_on_seed_and_scene():
    a = sampling.scene_rng(0, 3).random(4)
    np.testing.assert_array_equal(a, sampling.scene_rng(0, 3).random(4))
    assert not np.allclose(a, sampling.scene_rng(0, 4).random(4))
    assert not np.allclose(a, sampling.scene_rng(1, 3).random(4))


def test_config_rejects_bad_values():
    for kwargs in ({"sample": -1}, {"sampling": "all"}, {"valid_fraction": 1.5}, {"chunk": 0}, {"x_axis": "q"}):
        with pytest.raises(ValueError, match=next(iter(kwargs))):
            MismatchConfig(**kwargs)


# ---------------------------------------------------------------- expansion


def test_expand_matches_dense_to_grasps_in_camera_frame():
    rng = np.random.default_rng(7)
    n = 4
    points = rng.normal(size=(n, 3)).astype(np.float32) * 0.05
    offsets = np.zeros((n, 300, 12, 4, 3), np.float32)
    offsets[..., 0] = np.arange(12)[None, None, :, None] * np.pi / 12
    offsets[..., 1] = (np.arange(4)[None, None, None, :] + 1) * 0.01
    offsets[..., 2] = rng.uniform(0.01, 0.1, size=(n, 300, 12, 4))
    scores, _ = _dense(rng, n)
    entries = (np.array([0, 3, 2]), np.array([0, 150, 299]), np.array([0, 5, 11]), np.array([0, 1, 3]))
    g = expand_entries(points, offsets, scores, object_id=11, entries=entries)
    views = fibonacci_views()
    np.testing.assert_allclose(g.approaches, -views[entries[1]] / np.linalg.norm(views[entries[1]], axis=1)[:, None],
                               atol=1e-6)
    np.testing.assert_allclose(g.translations, points[entries[0]], atol=1e-7)
    np.testing.assert_allclose(g.widths, offsets[entries + (2,)], atol=1e-7)
    np.testing.assert_allclose(g.scores, 1.1 - scores[entries], atol=1e-6)
    assert np.all(g.object_ids == 11)
    T = np.eye(4)
    T[:3, :3] = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1]])
    T[:3, 3] = [0.1, -0.2, 0.5]
    p, v, a, d = entries
    direct = dense_to_grasps(points, offsets, scores, pose=T, point_idx=p, view_idx=v, angle_idx=a, depth_idx=d,
                             object_id=11)
    np.testing.assert_allclose(g.transformed(T).array, direct, atol=1e-6)


def test_shape_checks_name_file_and_shapes(tmp_path):
    scores = np.zeros((5, 300, 12, 4), np.float32)
    with pytest.raises(GraspNetFormatError, match=r"000_labels.npz.*\(5, 300, 12, 3\)"):
        check_score_shapes(np.zeros((5, 300, 12, 3)), scores > 0, label_path=tmp_path / "000_labels.npz",
                           collision_path=tmp_path / "c.npz")
    with pytest.raises(GraspNetFormatError, match=r"collision_labels.npz.*\(4, 300, 12, 4\)"):
        check_score_shapes(scores, np.zeros((4, 300, 12, 4), bool), label_path=tmp_path / "000_labels.npz",
                           collision_path=tmp_path / "collision_labels.npz")
    assert check_score_shapes(scores, scores > 0, label_path="a", collision_path="b") == 5
    with pytest.raises(GraspNetFormatError, match="points"):
        check_geometry_shapes(np.zeros((4, 3)), np.zeros((5, 300, 12, 4, 3)), num_points=5, label_path="x.npz")
    with pytest.raises(GraspNetFormatError, match="offsets"):
        check_geometry_shapes(np.zeros((5, 3)), np.zeros((5, 300, 12, 4, 2)), num_points=5, label_path="x.npz")


# ---------------------------------------------------------------- counts


def _columns(rng, n, camera="kinect"):
    mu = rng.choice([-1.0, 0.1, 0.3, 0.5, 0.9], size=n).astype(np.float32)
    coll = rng.random(n) < 0.2
    cls = rng.integers(0, 3, size=n).astype(np.int8)
    score = np.where(cls == 0, -1.0, np.where(cls == 1, -0.5, rng.random(n))).astype(np.float32)
    collision = (cls == 0) & (rng.random(n) < 0.7)
    empty = (cls == 0) & ~collision
    part = np.where(collision, rng.choice(["palm", "stem", "left_finger"], size=n), "").astype(object)
    return {"orig_mu": mu, "orig_collision": coll, "cls": cls, "score": score, "collision": collision,
            "empty": empty, "part": part, "object_id": rng.integers(0, 3, size=n)}


def test_stats_counts_are_exact():
    rng = np.random.default_rng(8)
    cols = _columns(rng, 500)
    st = MismatchStats(config=MismatchConfig())
    st.update("kinect", cols)
    row = original_row(cols["orig_mu"], cols["orig_collision"])
    for r in range(3):
        for c in range(3):
            assert st.confusion[r, c] == np.count_nonzero((row == r) & (cols["cls"] == c))
    valid = row == 2
    s = st.summary()
    ov = s["originally_valid"]
    assert ov["grasps"] == valid.sum()
    assert ov["colliding"] == np.count_nonzero(valid & cols["collision"])
    assert ov["empty"] == np.count_nonzero(valid & cols["empty"])
    assert ov["share_colliding"] == pytest.approx(np.count_nonzero(valid & cols["collision"]) / valid.sum())
    assert ov["colliding_by_part"]["palm"] == np.count_nonzero(valid & (cols["part"] == "palm"))
    assert sum(s["collisions_by_part"].values()) == cols["collision"].sum()
    valid_t = valid & (cols["orig_mu"] <= 0.4)
    assert s["confusion_thresh"]["counts"][1] == [int(np.count_nonzero(valid_t & (cols["cls"] == c))) for c in range(3)]
    assert s["confusion"]["counts"][1] == st.confusion[2].tolist()
    assert sum(map(sum, s["confusion"]["counts"])) == 500
    obj1 = s["per_object"]["1"]
    sel = cols["object_id"] == 1
    assert obj1["grasps"] == sel.sum() and obj1["orig_valid_collision"] == np.count_nonzero(sel & valid & cols["collision"])
    assert st.hist2d.sum() == 500 and st.label_hist["kinect"].sum() == 500


def test_stats_merge_equals_update_on_concatenation():
    rng = np.random.default_rng(9)
    a, b = _columns(rng, 200), _columns(rng, 300)
    sa, sb, sall = MismatchStats(), MismatchStats(), MismatchStats()
    sa.update("kinect", a)
    sb.update("realsense", b)
    sb.skipped.append({"scene": 0, "object_id": 3, "reason": "x"})
    sa.merge(sb)
    sall.update("kinect", a)
    sall.update("realsense", b)
    np.testing.assert_array_equal(sa.confusion, sall.confusion)
    np.testing.assert_array_equal(sa.hist2d, sall.hist2d)
    assert sa.part_of_valid == sall.part_of_valid
    assert set(sa.label_hist) == {"kinect", "realsense"}
    sa.merge(sb)  # a skip reported by several tasks is listed once
    assert len(sa.summary()["skipped"]) == 1


def test_original_score_and_figure_x():
    mu = np.array([0.1, 0.4, -1.0, 0.2], np.float32)
    coll = np.array([False, False, False, True])
    np.testing.assert_allclose(original_score(mu, coll), [1.0, 0.7, -1.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(figure_x(mu, coll, "mu"), mu)
    np.testing.assert_array_equal(original_row(mu, coll), [2, 2, 1, 0])


# ---------------------------------------------------------------- table and figures


def _table_columns(rng, n):
    c = _columns(rng, n)
    return {
        "scene": np.full(n, 3), "camera": np.full(n, "kinect", dtype=object), "frame": np.zeros(n),
        "object_id": c["object_id"], "point": np.arange(n), "view": np.arange(n) % 300, "angle": np.arange(n) % 12,
        "depth": np.arange(n) % 4, "width": np.full(n, 0.05), "grasp_depth": np.full(n, 0.02),
        "orig_mu": c["orig_mu"], "orig_collision": c["orig_collision"], "orig_self_collision": np.zeros(n, bool),
        "orig_valid": (c["orig_mu"] > 0) & ~c["orig_collision"],
        "orig_valid_thresh": (c["orig_mu"] > 0) & (c["orig_mu"] <= 0.4) & ~c["orig_collision"],
        "orig_score": original_score(c["orig_mu"], c["orig_collision"]), "cls": c["cls"], "score": c["score"],
        "mu_min": np.full(n, np.inf), "collision": c["collision"], "empty": c["empty"], "part": c["part"],
        "part_index": np.where(c["collision"], 1, -1), "assigned_object": c["object_id"],
        "agreement": np.full(n, "agree", dtype=object),
    }


def test_table_round_trip(tmp_path):
    rng = np.random.default_rng(10)
    cols = _table_columns(rng, 50)
    t = to_table(cols)
    assert t.schema == SCHEMA and t.num_rows == 50
    with pytest.raises(ValueError, match="missing"):
        to_table({k: v for k, v in cols.items() if k != "part"})
    parts = []
    for i in range(2):
        w = PartWriter(tmp_path / "parts" / f"p{i}.parquet")
        w.write(cols)
        w.write(cols)
        parts.append(w.close())
    broken = PartWriter(tmp_path / "parts" / "broken.parquet")
    broken.write(cols)
    broken.abort()
    assert sorted(p.name for p in (tmp_path / "parts").iterdir()) == ["p0.parquet", "p1.parquet"]
    rows = merge_parts(parts, tmp_path / "m.parquet", {"gripper": "full_body"})
    assert rows == 200
    back = pq.read_table(tmp_path / "m.parquet")
    assert tuple(back.column_names) == COLUMNS
    assert back.num_rows == 200
    assert b"full_body" in back.schema.metadata[b"gtg_data.mismatch"]
    np.testing.assert_array_equal(back.column("point").to_numpy()[:50], np.arange(50))


def test_figures_are_written(tmp_path):
    import matplotlib.image as mpimg

    rng = np.random.default_rng(11)
    st = MismatchStats()
    st.update("kinect", _columns(rng, 400))
    st.update("realsense", _columns(rng, 100))
    for fn, name in ((plot_mismatch, "m.png"), (plot_label_histogram, "h.png")):
        path = fn(st, tmp_path / name)
        img = mpimg.imread(path)
        assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 300
        assert img[..., :3].std() > 0.05  # not a blank canvas
    filled = read_png(tmp_path / "m.png")
    assert saturated(filled) > 2000  # the viridis cells of the 500 grasps
    empty = read_png(plot_mismatch(MismatchStats(), tmp_path / "e.png"))
    assert empty.shape == filled.shape == (600, 768, 3)  # 6.4 x 5 in at 120 dpi
    assert saturated(empty) == 0 and 0.01 < ink_share(empty) < 0.3  # axes and title, no cells
