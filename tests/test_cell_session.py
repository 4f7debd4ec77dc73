"""A tiny simulated clearing session end to end: table, MCAP contents, replay reproduces the logged
choices (also from a truncated copy), export to the GraspNet layout, CLI verbs."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from gtg_data.cell import CellConfig, format_table, replay_session, run_cell
from gtg_data.cell.export import export_scene
from gtg_data.cell.pipeline import PolicyConfig, choose, near_failed
from gtg_data.cell.replay import summarise_outcomes
from gtg_data.cell.session import SceneResult
from gtg_data.cli.main import main
from gtg_data.config import to_dict
from gtg_data.grasp import GraspArray
from gtg_data.sessions import SessionLogError, read_session, topics


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    out = tmp_path_factory.mktemp("cell")
    cfg = CellConfig(max_attempts=2)
    cfg = replace(cfg, camera=cfg.camera.scaled(0.5), scene=replace(cfg.scene, min_objects=5, max_objects=5))
    before = to_dict(cfg)
    report = run_cell(out, num_scenes=1, seed=3, config=cfg, show_progress=False)
    assert to_dict(cfg) == before  # the caller's config is read, not changed
    return out, report


def test_session_terminates_with_table(session):
    out, report = session
    assert len(report.scenes) == 1
    s = report.scenes[0]
    assert s.objects == 5 and 1 <= s.attempts <= 2 and 0 <= s.successes <= s.attempts
    text = format_table(report.scenes)
    assert "Success Rate" in text and "Completion Rate" in text
    assert (out / "table.txt").read_text().startswith("table:robotics_experiments")
    import pyarrow.parquet as pq

    att = pq.read_table(out / "attempts.parquet").to_pydict()  # one row per attempt, outcomes as reported
    assert len(att["attempt"]) == s.attempts and sum(bool(x) for x in att["success"]) == s.successes


def test_session_log_contents(session):
    out, report = session
    log = read_session(out / "session.mcap")
    assert log.complete
    counts = log.counts()
    s = report.scenes[0]
    n_caps = counts[topics.DEPTH]
    assert n_caps >= s.attempts
    for t in (topics.COLOR, topics.CAMERA_INFO, topics.TF, topics.POINTS, topics.CANDIDATES):
        assert counts[t] == n_caps
    assert counts[topics.OUTCOME] == s.attempts
    assert counts[topics.CHOSEN] == s.attempts
    assert counts[topics.JOINT_COMMAND] == 4 * s.attempts  # above, descend, lift, place
    assert counts[topics.GRIPPER] == 3 * s.attempts  # open, close, open
    assert {"gtg.session", "gtg.robot", "gtg.calibration", "gtg.model"} <= set(log.metadata)
    assert log.metadata["gtg.model"]["name"] == "heuristic"
    rows = summarise_outcomes(log)
    assert rows == report.scenes
    # each logged choice is the best finite score among executable candidates
    for c in log.candidates():
        if c.chosen_index >= 0:
            assert c.executable[c.chosen_index]
            assert c.scores[c.chosen_index] == np.nanmax(c.scores)


def test_replay_reproduces_logged_choices(session):
    out, report = session
    rep = replay_session(out / "session.mcap", show_progress=False)
    assert len(rep.comparisons) == report.scenes[0].attempts
    assert all(c.same_grasp for c in rep.comparisons)
    assert all(c.new_index == c.logged_index for c in rep.comparisons)
    assert all(abs(c.score_change) < 1e-6 for c in rep.comparisons)
    assert rep.scenes == report.scenes


def test_truncated_copy_replays_its_complete_part(session, tmp_path):
    out, report = session
    data = (out / "session.mcap").read_bytes()
    full = read_session(out / "session.mcap")
    # cut halfway: the first attempt (flushed) must still replay
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    log = read_session(cut)
    assert not log.complete and log.notes
    n = len([c for c in log.candidates() if c.chosen_index >= 0])
    assert n > 0, "the 60 % cut must keep at least the first attempt (seeded session)"
    rep = replay_session(cut, show_progress=False)
    assert len(rep.comparisons) == n <= len(full.candidates())
    assert all(c.same_grasp for c in rep.comparisons)


def test_replay_with_a_lost_capture_compares_each_attempt_with_its_own_capture(session, tmp_path):
    from mcap.reader import make_reader

    out, report = session
    assert report.scenes[0].attempts >= 2, "the seeded session makes at least two attempts"
    path = out / "session.mcap"
    first = read_session(path).topic(topics.DEPTH)[0].log_time
    with open(path, "rb") as fh:
        ci = next(c for c in make_reader(fh).get_summary().chunk_indexes if c.message_start_time == first)
    data = bytearray(path.read_bytes())
    data[ci.chunk_start_offset + 60] ^= 0xFF  # the first capture's depth image is lost
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    log = read_session(bad)
    assert not log.complete and len(log.captures()) == len(read_session(path).captures()) - 1
    rep = replay_session(bad, show_progress=False)
    # attempt 1 has no capture any more: skipped, not scored on the capture of attempt 2
    assert [c.attempt for c in rep.comparisons] == list(range(2, report.scenes[0].attempts + 1))
    assert all(c.same_grasp and c.new_index == c.logged_index for c in rep.comparisons)
    assert any("attempt 1: capture 0 missing" in n for n in rep.notes)


def test_session_without_captures_is_refused(tmp_path):
    from gtg_data.sessions import SessionWriter

    with SessionWriter(tmp_path / "empty.mcap") as w:
        w.metadata("gtg.session", {"seed": 0})
    with pytest.raises(SessionLogError, match="no captures"):
        replay_session(tmp_path / "empty.mcap", show_progress=False)
    with pytest.raises(SessionLogError, match="no captures"):
        export_scene(tmp_path / "empty.mcap", tmp_path / "out")


def test_export_scene_is_readable_by_graspnet_reader(session, tmp_path):
    out, _ = session
    assert main(["export-scene", str(out / "session.mcap"), str(tmp_path / "gn")]) == 0
    from gtg_data.graspnet import GraspNetRoot

    root = GraspNetRoot(tmp_path / "gn")
    assert root.scene_ids == [0]
    cam = root.scene(0).camera("kinect")
    n_caps = read_session(out / "session.mcap").counts()[topics.DEPTH]
    assert cam.frame_ids == list(range(n_caps))
    f = cam.frame(0)
    assert f.depth.shape == (720, 1280)
    from gtg_data.geometry import transform_points

    pts = transform_points(f.camera_pose_table, f.point_cloud(mask=None).points)
    assert abs(np.median(pts[:, 2])) < 0.005  # the table top is z = 0 of the exported table frame
    assert (f.label > 0).any()


def test_cli_cell_and_replay_summary(tmp_path, capsys):
    rc = main(["cell", "--scenes", "1", "--objects", "5", "--max-attempts", "1", "--image-scale", "0.25",
               "--seed", "1", "--out", str(tmp_path / "c")])
    assert rc == 0
    out = capsys.readouterr().out
    assert "Completion Rate" in out and "scorer: heuristic" in out
    assert main(["replay", str(tmp_path / "c" / "session.mcap"), "--summary-only"]) == 0
    assert "Success Rate" in capsys.readouterr().out


def test_cli_bad_objects_range():
    with pytest.raises(SystemExit):
        main(["cell", "--objects", "8-5"])


def test_policy_helpers():
    assert choose(np.array([np.nan, 0.2, 0.9, 0.9], np.float32)) == 2
    assert choose(np.array([np.nan], np.float32)) == -1
    R = np.array([[0, 1, 0], [0, 0, -1], [-1, 0, 0]], float).T  # approach -z, closing +y... any proper rotation
    g = GraspArray.from_components(np.stack([R, R]), [[0, 0, 0], [0.05, 0, 0]], 0.1)
    m = near_failed(g, g.array[:1], PolicyConfig())
    np.testing.assert_array_equal(m, [True, False])


def test_format_table_matches_paper_layout():
    rows = [SceneResult(scene=s, objects=o, successes=k, attempts=a, cleared=True, stop_reason="")
            for s, o, k, a in ((1, 5, 5, 5), (2, 5, 5, 6), (3, 6, 6, 7), (4, 8, 8, 8), (5, 6, 6, 7))]
    text = format_table(rows)
    assert "30 / 33 = 91%" in text and "5 / 5 = 100%" in text


def test_cli_missing_calibration_is_a_clear_error(tmp_path, capsys):
    assert main(["cell", "--calibration", str(tmp_path / "none.toml"), "--out", str(tmp_path / "o")]) == 2
    assert "calibration file not found" in capsys.readouterr().err


def test_ensemble_scorer_on_a_few_candidates(tmp_path):
    torch = pytest.importorskip("torch")
    from gtg_data.candidates.topdown import topdown_rotations
    from gtg_data.cell.scoring import EnsembleScorer, make_scorer
    from gtg_data.errors import GtgDataError
    from gtg_data.model import GtGNet, GtGNetConfig, save_checkpoint

    with pytest.raises(ValueError, match="--ensemble"):
        make_scorer("ensemble")
    with pytest.raises(GtgDataError, match="no model checkpoints"):
        EnsembleScorer(tmp_path)
    for i in range(2):
        torch.manual_seed(i)
        save_checkpoint(tmp_path / f"m{i}.pt", GtGNet(GtGNetConfig(hidden=8, predictor=(16, 8))))
    scorer = make_scorer("auto", tmp_path)
    rng = np.random.default_rng(0)
    pts = rng.uniform(-0.05, 0.05, (800, 3)).astype(np.float32)
    R = topdown_rotations(np.deg2rad([0.0, 30.0, 60.0]))
    g = GraspArray.from_components(R, rng.uniform(-0.02, 0.02, (3, 3)), 0.1)
    s = scorer.score(pts, g)
    assert s.shape == (3,) and np.isfinite(s).all()
    np.testing.assert_array_equal(s, scorer.score(pts, g))  # deterministic (eval mode)
    assert scorer.describe()["members"] == ["m0.pt", "m1.pt"] and len(scorer.describe()["model_hash"]) == 16
