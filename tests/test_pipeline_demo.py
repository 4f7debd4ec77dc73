"""End to end with the real stages: `gtg-data demo` on tiny settings, and `gtg-data run` with broken inputs."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from gtg_data.cli.main import main
from gtg_data.pipeline import demo as demo_mod
from gtg_data.store import open_store
from gtg_data.testing.images import read_png, saturated


def _tiny(cfg):
    """The demo recipe with 20 GPG samples per cloud (the recipe's 60 is for `make demo`)."""
    gpg = dataclasses.replace(cfg.candidates.gpg, num_samples=20)
    return dataclasses.replace(cfg, candidates=dataclasses.replace(cfg.candidates, gpg=gpg))


def _tiny_demo(out) -> int:
    """`gtg-data demo --no-train` on 1 scene x kinect with the tiny recipe."""
    original = demo_mod.demo_config
    demo_mod.demo_config = lambda *a, **k: _tiny(original(*a, **k))
    try:
        return main(["demo", "--out", str(out), "--scenes", "1", "--cameras", "kinect", "--workers", "1",
                     "--no-train"])
    finally:
        demo_mod.demo_config = original


@pytest.fixture(scope="module")
def demo_out(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    return out, _tiny_demo(out)


def test_demo_builds_a_store(demo_out, capsys):
    out, rc = demo_out
    assert rc == 0
    store = open_store(out / "store.zarr")
    assert [u.key for u in store.units] == ["s0000_kinect_f0000"]
    n = store.num_graphs
    assert n > 0
    cls = store.column("cls")
    assert set(np.unique(cls)) <= {0, 1, 2} and len(cls) == n
    g = store.read_graphs("s0000_kinect_f0000", 0, min(n, 16))
    nodes = np.diff(g.node_ptr)
    assert np.all(nodes <= 140) and g.nbr.shape[1] == 5
    assert np.all(g.nbr < np.repeat(nodes, nodes)[:, None])  # neighbour indices are local to their graph
    assert saturated(read_png(out / "score_histogram.png")) > 500  # the store's score bars
    assert store.meta.source["kind"] == "synthetic"
    # a second demo run reuses the synthesized root and the committed unit
    rc2 = _tiny_demo(out)
    text = capsys.readouterr().out
    assert rc2 == 0 and "1 skipped" in text and "units        1 committed" in text
    assert open_store(out / "store.zarr").num_graphs == n


def test_run_records_broken_frames_and_exits_nonzero(demo_out, tmp_path, capsys):
    out, _ = demo_out
    root = tmp_path / "graspnet"
    import shutil

    shutil.copytree(out / "graspnet", root)
    scene = root / "scenes" / "scene_0000"
    depth = scene / "kinect" / "depth" / "0000.png"
    cv2.imwrite(str(depth), np.zeros(cv2.imread(str(depth), cv2.IMREAD_UNCHANGED).shape, np.uint16))
    recipe = tmp_path / "r.toml"
    recipe.write_text('name = "broken"\n[load]\nscenes = "0-1"\ncameras = ["kinect"]\n'
                      '[candidates.gpg]\nnum_samples = 20\n[run]\nretries = 0\n')
    store = tmp_path / "s.zarr"
    rc = main(["run", str(recipe), "--root", str(root), "--store", str(store), "--workers", "1"])
    text = capsys.readouterr().out
    assert rc == 1
    manifest = open_store(store).manifest()
    assert manifest["s0000_kinect_f0000"]["status"] == "failed"
    assert "no valid depth" in manifest["s0000_kinect_f0000"]["error"]
    assert manifest["s0001_kinect_f0000"]["status"] == "failed"  # scene 1 is not in the root
    assert "scene_0001" in manifest["s0001_kinect_f0000"]["error"]
    assert "2 failed" in text


def test_run_cli_rejects_bad_arguments(tmp_path, capsys):
    recipe = Path(__file__).resolve().parents[1] / "pipelines" / "demo.toml"
    assert main(["run", str(recipe), "--root", str(tmp_path), "--store", str(tmp_path / "s"),
                 "--scenes", "9-3"]) == 2
    assert "9-3" in capsys.readouterr().err
    assert main(["run", str(tmp_path / "none.toml")]) == 2


def test_demo_train_step_wiring(demo_out, monkeypatch):
    """The train -> predict -> evaluate step calls the library on the demo's store, root and frames."""
    import gtg_data.evaluation as evaluation
    import gtg_data.predict as predict
    import gtg_data.train as train
    from gtg_data.demo import DemoTrainConfig, train_predict_evaluate
    from gtg_data.errors import GtgDataError

    out, _ = demo_out
    calls = {}

    class FakeEnsemble:
        def to(self, device):
            return self

    def fake_train(store, model, *, config, resume=False, show_progress=True):
        calls["train"] = (store.url, model, config, resume)
        return {"members": [{"index": 0, "best_val_mse": 0.1, "best_epoch": 0}]}

    def fake_predict(root, scenes, camera, *, frames, ensemble, pipeline_config, dump, config, device=None):
        calls["predict"] = (root, scenes, camera, frames, dump, config.plot_top)
        return [{"scene": 0}]

    def fake_evaluate(dump, root, camera, scenes, frames):
        calls["evaluate"] = (dump, root, camera, scenes, frames)
        return {"scenes": {}, "splits": {}, "overall": {"ap": 0.5}, "frames": []}

    monkeypatch.setattr(train, "train_ensemble", fake_train)
    monkeypatch.setattr(train, "load_trained_ensemble", lambda path, map_location=None: FakeEnsemble())
    monkeypatch.setattr(predict, "predict_frames", fake_predict)
    monkeypatch.setattr(evaluation, "evaluate_dump", fake_evaluate)
    cfg = demo_mod.demo_config(out, num_scenes=1, cameras="kinect")
    res = train_predict_evaluate(cfg, out, config=DemoTrainConfig(epochs=1, camera="kinect"), show_progress=False)
    store_url, model, train_cfg, resume = calls["train"]
    assert store_url == str(cfg.store) and model == out / "model" and train_cfg.epochs == 1 and not resume
    assert train_cfg.loader.batch_size == DemoTrainConfig().batch_size
    assert calls["predict"] == (cfg.root, [0], "kinect", [0], out / "dump", 0)
    assert calls["evaluate"] == (out / "dump", cfg.root, "kinect", [0], [0])
    assert json.loads((out / "eval_kinect.json").read_text())["overall"]["ap"] == 0.5 == res["evaluate"]["overall"]["ap"]
    # a failing step stops the demo: no evaluation after a failed prediction
    calls.clear()

    def broken(*a, **k):
        raise GtgDataError("predict failed")

    monkeypatch.setattr(predict, "predict_frames", broken)
    with pytest.raises(GtgDataError, match="predict failed"):
        train_predict_evaluate(cfg, out, show_progress=False)
    assert "train" in calls and "evaluate" not in calls


def test_real_relabel_only_rerun(demo_out, tmp_path):
    """Real stages: a label-only change relabels the stored candidates; graphs stay, labels follow the setting."""
    import shutil

    from gtg_data.pipeline import run_pipeline

    out, _ = demo_out
    store = shutil.copytree(out / "store.zarr", tmp_path / "store.zarr")
    cfg = _tiny(demo_mod.demo_config(out, num_scenes=1, cameras="kinect", workers=1))
    before = open_store(store)
    g0, s0, c0 = before.read_graphs("s0000_kinect_f0000"), before.column("score"), before.column("cls")
    exact = dataclasses.replace(cfg, store=str(store), label=dataclasses.replace(cfg.label, quantize=False))
    summary = run_pipeline(exact, show_progress=False)
    assert summary.ok and len(summary.relabelled) == 1 and not summary.built
    after = open_store(store)
    g1, s1, c1 = after.read_graphs("s0000_kinect_f0000"), after.column("score"), after.column("cls")
    assert np.array_equal(g0.node_xyz, g1.node_xyz) and np.array_equal(g0.nbr, g1.nbr)
    assert np.array_equal(c0, c1)  # the class does not depend on quantisation
    assert np.array_equal(s0[c0 != 2], s1[c1 != 2])  # collision / low-quality scores are fixed values
    grid = np.round(s0[c0 == 2] * 11) / 11  # quantised feasible scores sit on the 0.1-mu grid: (1.2 - mu) / 1.1
    assert np.allclose(s0[c0 == 2], grid, atol=1e-5)
    assert np.all(s1[c1 == 2] >= s0[c0 == 2] - 1e-6)  # exact mu_min <= its grid value -> score >= quantised
    assert (c0 == 2).any() and not np.array_equal(s0, s1)  # there were feasible grasps, and they changed
    assert after.manifest()["s0000_kinect_f0000"]["config_hashes"]["label"] == exact.label_config_hash()
