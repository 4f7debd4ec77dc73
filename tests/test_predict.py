"""Inference and the ablation end to end on a small synthetic root: candidates -> graphs -> ensemble -> dump ->
GraspNet AP; plus the empty-candidate and bad-checkpoint paths."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from gtg_data.grasp import GraspArray
from gtg_data.loader import LoaderConfig
from gtg_data.model import GtGNetConfig
from gtg_data.testing.graphs import torch_single_thread
from gtg_data.testing.images import read_png, saturated
from gtg_data.train import TrainConfig


@pytest.fixture(autouse=True)
def _one_thread():
    with torch_single_thread():
        yield


def _tiny_train(**kw):
    base = dict(epochs=2, ensemble=2, device="cpu", plot_every=5,
                loader=LoaderConfig(batch_size=64, num_collision=500, num_low_quality=500),
                model=GtGNetConfig(hidden=16))
    base.update(kw)
    return TrainConfig(**base)


@pytest.fixture(scope="module")
def synth_store(tmp_path_factory):
    """A 3-scene synthetic RealSense root (frame 0) and the store the pipeline stages build from it."""
    from gtg_data.pipeline import config_from_recipe_dict, stages
    from gtg_data.pipeline.units import Unit, unit_seed
    from gtg_data.store import StoreWriter, open_store
    from gtg_data.synth import SynthConfig, synthesize

    d = tmp_path_factory.mktemp("e2e")
    root, url = d / "root", str(d / "store.zarr")
    synthesize(root, num_scenes=3, frames=1, seed=0, cameras=("realsense",), noise=False,
               config=SynthConfig(sdf_dim=32, min_objects=4, max_objects=5))
    cfg = config_from_recipe_dict({"root": str(root), "store": url, "candidates": {"gpg": {"num_samples": 60}},
                                   "load": {"scenes": "0-2", "cameras": ["realsense"], "frames": "0"}})
    recipe = cfg.to_recipe_dict()
    recipe.pop("run", None)
    w = StoreWriter(url, pipeline_config=recipe, source={"root": str(root), "kind": "synthetic"})
    for s in range(3):
        u = Unit(s, "realsense", 0)
        fr = stages.load_frame(str(root), s, "realsense", 0)
        cands = stages.make_candidates(fr, cfg, unit_seed(cfg.seed, u))
        labels = stages.make_labels(cands.grasps, fr, str(root), cfg)
        graphs = stages.make_graphs(stages.scene_points(fr, cfg), cands.grasps, cfg)
        w.write_unit(u.key, grasps=cands, provenance=None, labels=labels, graphs=graphs)
    w.finalize(show_progress=False)
    return root, open_store(url), cfg


def test_predict_frame_to_dump_and_evaluate(synth_store, tmp_path):
    from gtg_data.evaluation import evaluate_dump, read_dump_file
    from gtg_data.predict import PredictConfig, predict_frames, resolve_pipeline_config
    from gtg_data.train import load_trained_ensemble, read_ensemble_json, train_ensemble

    root, store, cfg = synth_store
    train_ensemble(store, tmp_path / "run", config=_tiny_train(), scenes=[0, 1], show_progress=False)
    ensemble_json = read_ensemble_json(tmp_path / "run")
    pcfg = resolve_pipeline_config(ensemble_json=ensemble_json)
    assert pcfg.candidates.gpg.num_samples == 60  # the store's recipe travels with the ensemble
    ens = load_trained_ensemble(tmp_path / "run")
    out = predict_frames(root, [2], "realsense", frames=[0], ensemble=ens, pipeline_config=pcfg,
                         dump=tmp_path / "dump", config=PredictConfig(plot_top=10))
    arr = np.load(tmp_path / "dump" / "scene_0002" / "realsense" / "0000.npy", allow_pickle=False)
    assert arr.dtype == np.float32 and arr.shape == (out[0]["num_grasps"], 17) and len(arr) > 0
    assert (np.diff(arr[:, 0]) <= 0).all()  # sorted by ensemble score
    unit = next(u for u in store.units if u.scene == 2)
    assert len(arr) == unit.num_graphs  # same candidates as the pipeline built for the store
    stored = np.sort(store.read_rows_columns(unit.row_start, unit.row_start + unit.num_graphs, ["grasp"])["grasp"][:, 13:16], axis=0)
    assert np.allclose(np.sort(arr[:, 13:16], axis=0), stored, atol=1e-6)
    png = read_png(tmp_path / "dump" / "scene_0002" / "realsense" / "0000.png")  # PNG beside the npy
    assert saturated(png, 0.35) > 200  # the 10 top grippers in score colours over the muted image
    read_dump_file(tmp_path / "dump" / "scene_0002" / "realsense" / "0000.npy")
    res = evaluate_dump(tmp_path / "dump", root, camera="realsense", scenes=[2], frames=[0])
    assert 0.0 <= res["overall"]["ap"] <= 1.0 and len(res["frames"]) == 1


def test_predict_cli_cloud_and_depth(synth_store, tmp_path, capsys):
    import cv2

    from gtg_data.cli.main import main
    from gtg_data.graspnet import GraspNetRoot
    from gtg_data.train import train_ensemble

    root, store, _ = synth_store
    train_ensemble(store, tmp_path / "run", config=_tiny_train(ensemble=1), scenes=[0, 1], show_progress=False)
    fr = GraspNetRoot(root).scene(2).camera("realsense").frame(0)
    np.save(tmp_path / "cloud.npy", fr.point_cloud(mask="workspace").points)
    assert main(["predict", "--model", str(tmp_path / "run"), "--dump", str(tmp_path / "d1"),
                 "--cloud", str(tmp_path / "cloud.npy"), "--scene", "2", "--plot-top", "5", "--camera", "realsense"]) == 0
    assert saturated(read_png(tmp_path / "d1" / "scene_0002" / "realsense" / "0000.png"), 0.35) > 100  # 5 grippers
    a = np.load(tmp_path / "d1" / "scene_0002" / "realsense" / "0000.npy")
    assert a.shape[1] == 17 and len(a) > 0 and (np.diff(a[:, 0]) <= 0).all()
    cv2.imwrite(str(tmp_path / "depth.png"), fr.depth_raw)
    np.save(tmp_path / "K.npy", fr.intrinsics)
    cv2.imwrite(str(tmp_path / "mask.png"), fr.workspace_mask.astype(np.uint8) * 255)
    assert main(["predict", "--model", str(tmp_path / "run"), "--dump", str(tmp_path / "d2"),
                 "--depth", str(tmp_path / "depth.png"), "--intrinsics", str(tmp_path / "K.npy"),
                 "--mask", str(tmp_path / "mask.png"), "--factor-depth", str(fr.factor_depth),
                 "--plot-top", "0", "--timings"]) == 0
    b = np.load(tmp_path / "d2" / "scene_0000" / "realsense" / "0000.npy")
    assert b.shape[1] == 17 and len(b) > 0
    err = capsys.readouterr().err  # --timings: one line per stage on stderr, stdout stays JSON
    for stage in ("start-up", "imports", "load model", "read inputs", "cloud + normals", "gpg", "inpaint", "scene cloud",
                  "graphs", "scoring", "total"):
        assert any(line.startswith(stage) for line in err.splitlines()), (stage, err)
    assert main(["predict", "--model", str(tmp_path / "run"), "--dump", str(tmp_path / "d3")]) == 2  # no input


def test_empty_candidates_give_empty_output(synth_store, tmp_path):
    from gtg_data.model import Ensemble, GtGNet
    from gtg_data.predict import predict_candidates, write_dump

    _, _, cfg = synth_store
    with pytest.warns(UserWarning, match="no grasp candidates"):
        g = predict_candidates(np.zeros((10, 3), np.float32), GraspArray.empty(), Ensemble([GtGNet()]),
                               pipeline_config=cfg)
    assert g.array.shape == (0, 17)
    p = write_dump(tmp_path, g, scene=1, camera="kinect", frame=3)
    assert np.load(p).shape == (0, 17)


def test_ablation_end_to_end(synth_store, tmp_path):
    from gtg_data.ablate import AblationConfig, format_table, run_ablation

    root, store, _ = synth_store
    cfg = AblationConfig(frame_step=1, train=_tiny_train())
    res = run_ablation(store, root, tmp_path, config=cfg, show_progress=False)
    assert res["test_scenes"] == [2] and res["train_scenes"] == [0, 1]
    assert [r["variant"] for r in res["rows"]] == ["inside_only", "inside_outside", "ensemble"]
    assert [r["num_models"] for r in res["rows"]] == [1, 1, 2]
    for r in res["rows"]:
        assert 0.0 <= r["ap"] <= 100.0
    saved = json.loads((tmp_path / "ablation.json").read_text())
    assert saved["rows"] == json.loads(json.dumps(res["rows"]))
    assert "synthetic" in format_table(res)
    # the inside-only run really trained with outside nodes dropped
    man = json.loads((tmp_path / "inside_only" / "ensemble.json").read_text())
    assert man["config"]["loader"]["inside_only"] is True
    with pytest.raises(ValueError, match="at least 2 training scenes"):
        run_ablation(store, root, tmp_path / "x", config=dataclasses.replace(cfg, test_scenes=(1, 2)), show_progress=False)


def test_one_scorer_for_predict_and_the_cell_respects_inside_only(synth_store, tmp_path):
    """The cell's EnsembleScorer scores through gtg_data.predict (same numbers), inside-only when trained so."""
    from gtg_data.cell.scoring import EnsembleScorer
    from gtg_data.pipeline import stages
    from gtg_data.predict import PredictConfig, predict_candidates, score_candidates
    from gtg_data.train import load_trained_ensemble, train_ensemble

    root, store, cfg = synth_store
    tc = _tiny_train(epochs=1, ensemble=1)
    run = tmp_path / "inside"
    train_ensemble(store, run, config=dataclasses.replace(tc, loader=dataclasses.replace(tc.loader, inside_only=True)),
                   show_progress=False)
    fr = stages.load_frame(str(root), 0, "realsense", 0)
    pts = stages.scene_points(fr, cfg)
    grasps = stages.make_candidates(fr, cfg, 0).grasps[:40]
    scorer = EnsembleScorer(run)
    assert scorer.inside_only and scorer.describe()["inside_only"]
    ens = load_trained_ensemble(run)
    inside = score_candidates(pts, grasps, ens, graph_config=scorer.graph_config, config=PredictConfig(inside_only=True))
    both = score_candidates(pts, grasps, ens, graph_config=scorer.graph_config, config=PredictConfig(inside_only=False))
    got = scorer.score(pts, grasps)
    np.testing.assert_allclose(got, inside, rtol=1e-5, atol=1e-6)
    assert not np.allclose(got, both, atol=1e-6)  # the outside nodes would change the scores
    pred = predict_candidates(pts, grasps, ens, pipeline_config=cfg, config=PredictConfig(inside_only=True))
    np.testing.assert_allclose(np.sort(pred.scores), np.sort(got), rtol=1e-5, atol=1e-6)


def test_predict_lone_frame_dir_names_camera_and_frame(synth_store, tmp_path, graspnet_example_dir, capsys):
    """--frame-dir (graspnet-baseline demo layout): K and depth factor from meta.mat, the camera from K (the
    example is a Kinect frame, so kinect/), the PNG beside the npy and titled with the frame folder."""
    from gtg_data.cli.main import main
    from gtg_data.train import train_ensemble

    _, store, _ = synth_store
    train_ensemble(store, tmp_path / "run", config=_tiny_train(ensemble=1), scenes=[0, 1], show_progress=False)
    dump = tmp_path / "dump"
    recipe = tmp_path / "recipe.toml"
    recipe.write_text("[candidates.gpg]\nnum_samples = 40\n")
    assert main(["predict", "--model", str(tmp_path / "run"), "--dump", str(dump), "--frame-dir",
                 str(graspnet_example_dir), "--plot-top", "10", "--recipe", str(recipe)]) == 0
    cap = capsys.readouterr()
    summary = json.loads(cap.out)
    # a model trained briefly on synthesized scenes, scoring the real frame: said in the summary and on stderr
    assert "synthesized scenes" in summary["model"] and "epoch(s)" in summary["model"]
    assert "synthesized scenes only and scores a real frame" in summary["hint"] and "note:" in cap.err
    out = dump / "scene_0000" / "kinect" / "0000.npy"
    a = np.load(out)
    assert a.shape[1] == 17 and len(a) > 0
    assert saturated(read_png(out.with_suffix(".png")), 0.35) > 200  # the grippers over the muted frame
    assert not (dump / "scene_0000" / "realsense").exists()
    # a realsense-K depth PNG goes under realsense/ without --camera; unknown intrinsics need --camera
    import cv2

    from gtg_data.graspnet import GraspNetRoot

    fr = GraspNetRoot(synth_store[0]).scene(2).camera("realsense").frame(0)
    cv2.imwrite(str(tmp_path / "depth.png"), fr.depth_raw)
    K = fr.intrinsics.copy()
    np.save(tmp_path / "K.npy", K)
    assert main(["predict", "--model", str(tmp_path / "run"), "--dump", str(tmp_path / "d2"), "--depth",
                 str(tmp_path / "depth.png"), "--intrinsics", str(tmp_path / "K.npy"), "--plot-top", "0",
                 "--recipe", str(recipe)]) == 0
    assert (tmp_path / "d2" / "scene_0000" / "realsense" / "0000.npy").is_file()
    # --sample-on objects: GPG samples off the (fitted) table plane, so the grasps sit higher above the table
    assert main(["predict", "--model", str(tmp_path / "run"), "--dump", str(tmp_path / "d2o"), "--depth",
                 str(tmp_path / "depth.png"), "--intrinsics", str(tmp_path / "K.npy"), "--plot-top", "0",
                 "--recipe", str(recipe), "--sample-on", "objects"]) == 0
    T = np.asarray(fr.camera_pose_table, float)  # table <- camera

    def heights(dump):
        g = np.load(dump / "scene_0000" / "realsense" / "0000.npy")
        return (g[:, 13:16] @ T[:3, :3].T + T[:3, 3])[:, 2]

    low_cloud, low_objects = (np.mean(heights(d) < 0.01) for d in (tmp_path / "d2", tmp_path / "d2o"))
    assert low_objects < low_cloud
    K[0, 0] *= 1.3
    np.save(tmp_path / "K2.npy", K)
    assert main(["predict", "--model", str(tmp_path / "run"), "--dump", str(tmp_path / "d3"), "--depth",
                 str(tmp_path / "depth.png"), "--intrinsics", str(tmp_path / "K2.npy"), "--plot-top", "0"]) == 2


def _order(arr):
    return np.lexsort(arr[:, 1:].T[::-1])


def _rows(arr):
    return arr[np.lexsort(arr.T[::-1])]


def test_resident_predictor_equals_the_one_shot_functions(synth_store, tmp_path):
    """A Predictor loads the run once and gives the CLI's functions' grasps, call after call."""
    from gtg_data.graspnet import GraspNetRoot
    from gtg_data.predict import (
        PredictConfig,
        Predictor,
        predict_cloud,
        predict_depth,
        resolve_pipeline_config,
    )
    from gtg_data.timing import StageTimer
    from gtg_data.train import load_trained_ensemble, read_ensemble_json, train_ensemble

    root, store, _ = synth_store
    run = tmp_path / "run"
    train_ensemble(store, run, config=_tiny_train(), scenes=[0, 1], show_progress=False)
    assert (run / "scoring_weights.npz").is_file()  # training leaves the torch-free scoring export
    p = Predictor(run, device="cpu", threads=1, config=PredictConfig(seed=3))
    assert p.num_members == 2 and p.threads == 1 and p.pipeline_config.candidates.gpg.num_samples == 60
    assert p.describe()["form"] == "flat"  # the tests' GTG_DATA_SCORING
    fr = GraspNetRoot(root).scene(2).camera("realsense").frame(0)
    ens = load_trained_ensemble(run)
    pcfg = resolve_pipeline_config(ensemble_json=read_ensemble_json(run))
    ref, ref_pts = predict_depth(fr.depth, fr.intrinsics, fr.workspace_mask, ensemble=ens, pipeline_config=pcfg,
                                 config=PredictConfig(seed=3, scoring="plain", batch_size=16))
    for _ in range(2):  # resident: the second call gives the same as the first
        timer = StageTimer()
        got, pts = p.predict_depth(fr.depth, fr.intrinsics, fr.workspace_mask, timer=timer)
        np.testing.assert_array_equal(pts, ref_pts)
        # the same candidates with the same scores (near-ties may swap places: forms differ in float rounding)
        np.testing.assert_array_equal(_rows(got.array[:, 1:]), _rows(ref.array[:, 1:]))
        np.testing.assert_allclose(got.scores, ref.scores, rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(got.array[_order(got.array), 0], ref.array[_order(ref.array), 0],
                                   rtol=1e-5, atol=1e-6)
        assert {"graphs", "scoring", "scene cloud"} <= set(timer.seconds)
    cloud = fr.point_cloud(mask="workspace").points
    got, _ = p.predict_cloud(cloud)
    ref, _ = predict_cloud(cloud, ens, pcfg, config=PredictConfig(seed=3))
    np.testing.assert_array_equal(_rows(got.array[:, 1:]), _rows(ref.array[:, 1:]))
    np.testing.assert_allclose(got.scores, ref.scores, rtol=1e-5, atol=1e-5)
    one = Predictor(run, members=[1], device="cpu")
    assert one.num_members == 1
    with pytest.raises(ValueError, match="threads"):
        Predictor(run, threads=0)
