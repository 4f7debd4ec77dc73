"""What a user meets on the command line: one camera-default rule for every verb, clean --help texts, `info
--histogram` into a new folder, progress lines off a terminal, predict saying what its model was trained on."""

from __future__ import annotations

import dataclasses
import json
import re
import shutil

import numpy as np
import pytest

from gtg_data.cameras import resolve_camera, resolve_cameras, root_cameras
from gtg_data.cli.main import build_parser, main
from gtg_data.ids import format_ids, parse_ids
from gtg_data.progress import LineProgress, progress
from gtg_data.testing.images import read_png, saturated


def _verb_parsers():
    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    return sub.choices


def test_every_verb_help_is_clean():
    verbs = _verb_parsers()
    assert {"train", "predict", "simulate", "mismatch", "info", "view"} <= set(verbs)
    for name, p in verbs.items():
        text = p.format_help()
        assert "%%" not in text, (name, "a literal %% in the help")
        for action in p._actions:
            if not action.help:
                continue
            entry = " ".join(p._get_formatter()._expand_help(action).split())
            where = (name, action.dest, entry)
            assert "(default: None)" not in entry, where
            assert "(default: False)" not in entry, where
            assert len(re.findall(r"\bdefault\b", entry, re.IGNORECASE)) <= 1, where  # stated once
            if action.required:
                assert "default" not in entry.lower(), where


def test_verb_help_runs(capsys):
    """The help of the long-running verbs names the options their docs tell a user to set."""
    documented = {"train": ("--epochs", "--ensemble", "--resume", "--parallel", "--device"),
                  "simulate": ("--store", "--sample", "--friction", "--out"),
                  "predict": ("--model", "--dump", "--frame-dir", "--plot-top", "--device"),
                  "info": ("--histogram",)}
    for verb, flags in documented.items():
        with pytest.raises(SystemExit) as exc:
            main([verb, "--help"])
        assert exc.value.code == 0
        out = capsys.readouterr().out
        assert out.startswith("usage: gtg-data " + verb)
        for flag in flags:
            assert re.search(rf"^\s+{flag}\b", out, flags=re.M), (verb, flag)  # listed as an option, with its text


def _skeleton(tmp_path, cams_per_scene):
    root = tmp_path / "root"
    for sid, cams in enumerate(cams_per_scene):
        for c in cams:
            (root / "scenes" / f"scene_{sid:04d}" / c).mkdir(parents=True)
    return root


def test_camera_rule(tmp_path):
    kinect_only = _skeleton(tmp_path / "a", [["kinect"], ["kinect"]])
    assert root_cameras(kinect_only) == ("kinect",)
    assert resolve_camera(None, kinect_only) == "kinect"
    assert resolve_cameras(None, kinect_only) == ("kinect",)
    assert resolve_camera("realsense", kinect_only) == "realsense"  # named: used as given
    mixed = _skeleton(tmp_path / "b", [["kinect"], ["kinect", "realsense"]])
    assert resolve_camera(None, mixed, scenes=[0]) == "kinect"  # only the scenes asked for count
    with pytest.raises(ValueError, match="--camera is needed.*kinect and realsense"):
        resolve_camera(None, mixed)
    with pytest.raises(ValueError, match="--camera kinect,realsense"):
        resolve_cameras(None, mixed)  # verbs taking several cameras offer both
    assert resolve_cameras("realsense,kinect", mixed) == ("realsense", "kinect")
    with pytest.raises(ValueError, match="'webcam'"):
        resolve_camera("webcam", mixed)
    with pytest.raises(ValueError, match="no camera folder"):
        resolve_camera(None, _skeleton(tmp_path / "c", [[]]))
    with pytest.raises(ValueError, match="--camera is required"):
        resolve_camera(None, None)


@pytest.fixture(scope="module")
def kinect_root(synth_root, tmp_path_factory):
    """The synthesized fixture root with its RealSense frames removed: a Kinect-only root."""
    root = tmp_path_factory.mktemp("kinect_only") / "root"
    shutil.copytree(synth_root, root)
    for d in (root / "scenes").glob("scene_*/realsense"):
        shutil.rmtree(d)
    return root


@pytest.fixture(scope="module")
def tiny_model(tmp_path_factory):
    """A one-member ensemble trained one epoch on random graphs of a store marked as synthesized."""
    from gtg_data.loader import LoaderConfig
    from gtg_data.model import GtGNetConfig
    from gtg_data.testing.graphs import random_store, torch_single_thread
    from gtg_data.train import TrainConfig, train_ensemble

    store = random_store(300, seed=5, n_scenes=3, feasible=0.3, min_nodes=10, max_nodes=30)
    store.meta = dataclasses.replace(store.meta, source={"root": "data/synth", "kind": "synthetic"})
    run = tmp_path_factory.mktemp("tiny_model") / "run"
    cfg = TrainConfig(epochs=1, ensemble=1, device="cpu", model=GtGNetConfig(hidden=8),
                      loader=LoaderConfig(num_collision=50, num_low_quality=50, batch_size=64, block_graphs=64))
    with torch_single_thread():
        train_ensemble(store, run, config=cfg, show_progress=False)
    return run


def test_candidates_and_predict_default_to_the_only_camera(kinect_root, synth_root, tiny_model, tmp_path, capsys,
                                                             monkeypatch):
    out = tmp_path / "cand"
    assert main(["candidates", "--root", str(kinect_root), "--scene", "0", "--frame", "0", "--mode", "topdown",
                 "--out", str(out), "--max-plot", "0"]) == 0
    assert json.loads((out / "config.json").read_text())
    capsys.readouterr()
    # a root holding both cameras: a clear message, for every verb taking --camera
    for argv in (["candidates", "--root", str(synth_root), "--scene", "0", "--out", str(tmp_path / "c2")],
                 ["predict", "--model", str(tiny_model), "--dump", str(tmp_path / "d"), "--root", str(synth_root),
                  "--scene", "0", "--frame", "0"],
                 ["evaluate", str(tmp_path / "d"), "--root", str(synth_root)],
                 ["mismatch", "--root", str(synth_root), "--scenes", "0", "--out", str(tmp_path / "m")],
                 ["simulate", "--root", str(synth_root), "--scenes", "0", "--out", str(tmp_path / "s")],
                 ["ablate", str(tmp_path / "no_store"), "--root", str(synth_root), "--out", str(tmp_path / "a")]):
        assert main(argv) == 2, argv[0]
        err = capsys.readouterr().err
        assert "--camera is needed" in err and "kinect and realsense" in err, (argv[0], err)

    import gtg_data.predict as predict_mod

    seen = {}

    def fake_predict_frames(root, scenes, camera, *, frames, **kw):
        seen["camera"] = camera
        return [{"scene": scenes[0], "frame": frames[0], "num_grasps": 0}]

    monkeypatch.setattr(predict_mod, "predict_frames", fake_predict_frames)
    assert main(["predict", "--model", str(tiny_model), "--dump", str(tmp_path / "d"), "--root", str(kinect_root),
                 "--scene", "0", "--frame", "0"]) == 0
    assert seen["camera"] == "kinect"
    cap = capsys.readouterr()
    summary = json.loads(cap.out)
    # the summary says what the model was trained on; briefly trained: a hint (also on stderr)
    assert "1 member(s) trained 1 epoch(s)" in summary["model"] and "synthesized scenes" in summary["model"]
    assert "1 epoch(s)" in summary["hint"] and "note:" in cap.err
    assert "real frame" not in summary["hint"]  # synthetic model, synthesized root: no data mismatch


def test_training_summary_and_hints(tiny_model):
    from gtg_data.train import read_ensemble_json
    from gtg_data.train.provenance import data_hint, training_summary

    man = read_ensemble_json(tiny_model)
    assert man["store_source"] == {"root": "data/synth", "kind": "synthetic"}
    s = training_summary(man)
    assert s["data"] == "synthetic" and s["epochs"] == 1 and s["members"] == 1
    assert "synthesized scenes only and scores a real frame" in data_hint(s, "real")
    assert data_hint({**s, "epochs": 500}, "synthetic") is None
    assert "trained on real scenes" in data_hint({**s, "data": "real", "epochs": 500}, "synthetic")
    old = {k: v for k, v in man.items() if k != "store_source"}  # ensemble.json of older runs
    assert training_summary(old)["data"] == "unknown" and data_hint({**training_summary(old), "epochs": 500},
                                                                    "real") is None


def test_info_histogram_into_a_new_folder(tmp_path, capsys):
    from gtg_data.testing.graphs import write_random_store

    write_random_store(tmp_path / "s.zarr", units=2, per_unit=40, seed=1, finalize=True)
    png = tmp_path / "new" / "dir" / "hist.png"
    assert main(["info", str(tmp_path / "s.zarr"), "--histogram", str(png)]) == 0
    out = capsys.readouterr().out
    assert saturated(read_png(png)) > 1000 and "units" in out  # the bars are drawn and f"histogram    {png}" in out
    (tmp_path / "a_file").write_text("")
    assert main(["info", str(tmp_path / "s.zarr"), "--histogram", str(tmp_path / "a_file" / "h.png")]) == 2
    cap = capsys.readouterr()
    assert "units" in cap.out  # the summary still printed
    assert "--histogram" in cap.err and "a_file" in cap.err and "Traceback" not in cap.err


def test_line_progress_off_a_terminal(capsys):
    for _ in progress(range(3), desc="member 0", unit="epoch", lines=True):
        pass
    err = capsys.readouterr().err.splitlines()
    assert [e.split("  (")[0] for e in err] == ["member 0: epoch 1/3", "member 0: epoch 2/3", "member 0: epoch 3/3"]
    assert capsys.readouterr().err == ""
    bar = LineProgress(total=100, desc="simulate", unit="unit", min_interval=3600)  # throttled
    for _ in range(99):
        bar.set_postfix(trials=5)
        bar.update(1)
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("simulate: unit 1/100  trials=5")
    bar.update(1)  # the last step always shows
    assert capsys.readouterr().err.startswith("simulate: unit 100/100")
    resumed = LineProgress(range(2, 4), total=4, initial=2, desc="m", unit="epoch")
    list(resumed)
    assert [e.split("  (")[0] for e in capsys.readouterr().err.splitlines()] == ["m: epoch 3/4", "m: epoch 4/4"]
    for _ in progress(range(3), desc="quiet", lines=False):
        pass
    assert capsys.readouterr().err == ""  # without lines=True a bar off a terminal stays silent


@pytest.mark.parametrize("ids", [[0, 1, 2, 5, 7, 8], [3], [1, 3, 5], list(range(100))])
def test_format_ids_round_trips(ids):
    assert parse_ids(format_ids(np.array(ids))) == tuple(ids)
    assert format_ids([]) == "none"
