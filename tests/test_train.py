"""Ensemble training: scene folds, best-checkpoint selection, ensemble.json, exact resume."""

from __future__ import annotations

import csv
import json
import re
import warnings

import numpy as np
import pytest
import torch

from gtg_data.errors import GtgDataError
from gtg_data.loader import LoaderConfig
from gtg_data.model import GtGNetConfig, read_checkpoint
from gtg_data.testing.graphs import random_store, torch_single_thread
from gtg_data.testing.images import read_png, saturated
from gtg_data.train import TrainConfig, load_trained_ensemble, scene_folds, train_ensemble


@pytest.fixture(autouse=True)
def _one_thread():
    with torch_single_thread():
        yield

def _cfg(**kw):
    base = dict(epochs=3, ensemble=2, lr=0.01, device="cpu", plot_every=2,
                loader=LoaderConfig(num_collision=150, num_low_quality=150, batch_size=64, block_graphs=128,
                                    shuffle_buffer=256, resample_every=2),
                model=GtGNetConfig(hidden=16))
    base.update(kw)
    return TrainConfig(**base)


def test_scene_folds_paper_proportions_and_rotation():
    folds = scene_folds(range(100), 5, val_fraction=0.1, seed=0)
    vals = [set(f.val_scenes) for f in folds]
    assert all(len(v) == 10 and len(f.train_scenes) == 90 for v, f in zip(vals, folds))
    assert len(set().union(*vals)) == 50  # five disjoint held-out sets
    for f in folds:
        assert not set(f.train_scenes) & set(f.val_scenes)
    small = scene_folds([3, 5, 7], 5, val_fraction=0.1, seed=1)
    assert all(len(f.val_scenes) == 1 and len(f.train_scenes) == 2 for f in small)
    assert len({f.val_scenes for f in small}) == 3  # rotation covers every scene
    with pytest.raises(ValueError, match="at least 2 scenes"):
        scene_folds([4], 5)


@pytest.fixture(scope="module")
def store():
    return random_store(1500, seed=21, n_scenes=5, frames_per_scene=2, feasible=0.25, min_nodes=20, max_nodes=60)


def test_train_ensemble_outputs_and_best_checkpoint(store, tmp_path):
    man = train_ensemble(store, tmp_path, config=_cfg(), show_progress=False)
    saved = json.loads((tmp_path / "ensemble.json").read_text())
    assert saved["complete"] and len(saved["members"]) == 2
    assert saved["num_parameters_total"] == 2 * saved["members"][0]["num_parameters"]
    assert saved["store_hash"] == man["store_hash"]
    assert saturated(read_png(tmp_path / "loss_curves.png")) > 300  # the members' curves are drawn
    for m in saved["members"]:
        assert not set(m["train_scenes"]) & set(m["val_scenes"])
        with open(tmp_path / m["metrics"]) as fh:
            rows = list(csv.DictReader(fh))
        assert [int(r["epoch"]) for r in rows] == [0, 1, 2]
        vals = [float(r["val_mse"]) for r in rows]
        best = read_checkpoint(tmp_path / m["checkpoint"])
        assert best["epoch"] == int(np.argmin(vals)) == m["best_epoch"]
        assert best["val_mse"] == pytest.approx(min(vals))
        assert saturated(read_png(tmp_path / f"member_{m['index']}" / "loss_curve.png")) > 200  # its curves
    assert saved["members"][0]["val_scenes"] != saved["members"][1]["val_scenes"]
    ens = load_trained_ensemble(tmp_path)
    assert len(ens.models) == 2
    with pytest.raises(GtgDataError, match="--resume"):
        train_ensemble(store, tmp_path, config=_cfg(), show_progress=False)


def test_resume_continues_exactly(store, tmp_path):
    cfg4 = _cfg(epochs=4, ensemble=1)
    train_ensemble(store, tmp_path / "full", config=cfg4, show_progress=False)
    train_ensemble(store, tmp_path / "part", config=_cfg(epochs=2, ensemble=1), show_progress=False)
    train_ensemble(store, tmp_path / "part", config=cfg4, resume=True, show_progress=False)
    a = read_checkpoint(tmp_path / "full" / "member_0" / "last.pt")
    b = read_checkpoint(tmp_path / "part" / "member_0" / "last.pt")
    assert a["epoch"] == b["epoch"] == 3
    for k in a["state_dict"]:
        assert torch.equal(a["state_dict"][k], b["state_dict"][k]), k
    with open(tmp_path / "part" / "member_0" / "metrics.csv") as fh:
        assert [int(r["epoch"]) for r in csv.DictReader(fh)] == [0, 1, 2, 3]
    with pytest.raises(GtgDataError, match="different config"):
        train_ensemble(store, tmp_path / "part", config=_cfg(epochs=5, ensemble=1, lr=0.1), resume=True, show_progress=False)


def test_training_reduces_validation_error(tmp_path):
    # graphs whose score is a simple function of geometry: the model must learn it
    from gtg_data.loader import InMemoryStore
    from gtg_data.testing.graphs import random_csr

    csr = random_csr(1200, seed=5, min_nodes=20, max_nodes=40)
    g = np.repeat(np.arange(1200), np.diff(csr.node_ptr))
    frac_in = np.bincount(g, weights=csr.node_region == 0) / np.diff(csr.node_ptr)
    score = np.clip(2 * frac_in - 0.8, 0, 1).astype(np.float32)
    score[frac_in < 0.3] = -1.0
    scene = np.repeat(np.arange(4), 300).astype(np.int32)
    st = InMemoryStore(csr, {"score": score, "scene": scene}, chunk_graphs=64)
    man = train_ensemble(st, tmp_path, config=_cfg(epochs=6, ensemble=1), show_progress=False)
    with open(tmp_path / "member_0" / "metrics.csv") as fh:
        rows = list(csv.DictReader(fh))
    baseline = float(np.var(score[np.isin(scene, man["members"][0]["val_scenes"])]))
    assert man["members"][0]["best_val_mse"] < 0.5 * baseline
    assert float(rows[-1]["train_mse"]) < float(rows[0]["train_mse"])


def test_train_cli_on_zarr_store(tmp_path, capsys, caplog):
    from gtg_data.cli.main import main
    from gtg_data.testing.graphs import write_random_store

    write_random_store(tmp_path / "s.zarr", units=3, per_unit=150, seed=3)
    argv = ["train", str(tmp_path / "s.zarr"), "--out", str(tmp_path / "run"), "--epochs", "1", "--ensemble", "2",
            "--hidden", "16", "--batch-size", "64", "--num-collision", "80", "--num-low-quality", "500",
            "--device", "cpu"]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert main(argv) == 0
    cap = capsys.readouterr()
    # progress off a terminal: one line per member and epoch on stderr, with the losses
    assert re.search(r"member 0: epoch 1/1  train_mse=\d+\.\d+ val_mse=\d+\.\d+", cap.err)
    assert "member 1: epoch 1/1" in cap.err
    # the store has fewer negatives than the epoch sets ask: said once for the run, not per member and set
    assert not [w for w in caught if "fewer than" in str(w.message)]
    said = [r for r in caplog.records if "asked per epoch set" in r.getMessage()]
    assert len(said) == 1 and said[0].levelname == "WARNING" and "--num-low-quality" in said[0].getMessage()
    assert "member(s) 0,1" in said[0].getMessage()
    # a human summary, not JSON
    assert cap.out.startswith("trained 2 member(s)") and "member 1:" in cap.out and "best validation MSE" in cap.out
    with pytest.raises(json.JSONDecodeError):
        json.loads(cap.out)
    man = json.loads((tmp_path / "run" / "ensemble.json").read_text())
    assert f"{man['members'][0]['best_val_mse']:.4f} at epoch 1/1" in cap.out
    assert main(argv) == 2  # refuses to overwrite without --resume
    assert "--resume" in capsys.readouterr().err
    assert main(argv[:5] + ["2"] + argv[6:] + ["--resume", "--json"]) == 0  # extend to 2 epochs
    cap = capsys.readouterr()
    out = json.loads(cap.out)
    assert len(out["members"]) == 2 and out["device"] == "cpu"
    assert "member 0: epoch 2/2" in cap.err and "epoch 1/" not in cap.err  # resumed: counts from epoch 2
    man = json.loads((tmp_path / "run" / "ensemble.json").read_text())
    assert [m["epochs_done"] for m in man["members"]] == [2, 2]


@pytest.mark.parametrize("select_on", ["natural", "rebalanced"])
def test_best_epoch_selected_on_the_chosen_validation_set(store, tmp_path, select_on):
    # few negatives per draw, so the rebalanced validation set is a strict subset of the natural one
    cfg = _cfg(ensemble=1, select_on=select_on,
               loader=LoaderConfig(num_collision=20, num_low_quality=20, batch_size=64, block_graphs=128,
                                   shuffle_buffer=256, resample_every=2))
    man = train_ensemble(store, tmp_path, config=cfg, show_progress=False)
    m = man["members"][0]
    with open(tmp_path / m["metrics"]) as fh:
        rows = list(csv.DictReader(fh))
    in_val = int(np.isin(store.column("scene"), m["val_scenes"]).sum())
    for r in rows:
        assert int(r["val_graphs_natural"]) == in_val  # every graph of the held-out scenes
        assert int(r["val_graphs_rebalanced"]) < in_val
        assert float(r["val_mse"]) == float(r[f"val_mse_{select_on}"])
    chosen = [float(r[f"val_mse_{select_on}"]) for r in rows]
    assert m["best_epoch"] == int(np.argmin(chosen))
    assert read_checkpoint(tmp_path / m["checkpoint"])["val_mse"] == pytest.approx(min(chosen))
    with pytest.raises(ValueError, match="select_on"):
        TrainConfig(select_on="balanced")


def test_parallel_members_train_as_they_would_alone(store, tmp_path):
    """--parallel 2: two member processes (spawned, pinned), the same members and weights as one after another."""
    seq = train_ensemble(store, tmp_path / "seq", config=_cfg(epochs=2), show_progress=False)
    par = train_ensemble(store, tmp_path / "par", config=_cfg(epochs=2, parallel=2), show_progress=False)
    assert par["complete"] and [m["index"] for m in par["members"]] == [0, 1]
    for a, b in zip(seq["members"], par["members"]):
        assert (a["val_scenes"], a["best_epoch"]) == (b["val_scenes"], b["best_epoch"])
        assert a["best_val_mse"] == pytest.approx(b["best_val_mse"], rel=1e-4)
        wa = read_checkpoint(tmp_path / "seq" / a["checkpoint"])["state_dict"]
        wb = read_checkpoint(tmp_path / "par" / b["checkpoint"])["state_dict"]
        for k in wa:
            torch.testing.assert_close(wa[k], wb[k], rtol=1e-4, atol=1e-5)
    with pytest.raises(ValueError, match="parallel"):
        TrainConfig(parallel=0)


def test_damaged_run_folder_is_refused_naming_the_file(store, tmp_path):
    """Fault injection on a fresh run: an ensemble.json pointing out of its folder, a last.pt with NaN weights."""
    from gtg_data.errors import CheckpointError

    run = tmp_path / "run"
    train_ensemble(store, run, config=_cfg(epochs=1, ensemble=1), show_progress=False)
    ensemble_json = json.loads((run / "ensemble.json").read_text())
    (tmp_path / "elsewhere.pt").write_bytes((run / "member_0" / "best.pt").read_bytes())  # loadable if followed
    outside = {"../elsewhere.pt": "", str(tmp_path / "elsewhere.pt"): "", "/etc/passwd": "",
               "member_0/../../elsewhere.pt": ""}
    (run / "link.pt").symlink_to(tmp_path / "elsewhere.pt")
    outside["link.pt"] = ""
    for bad in outside:
        ensemble_json["members"][0]["checkpoint"] = bad
        (run / "ensemble.json").write_text(json.dumps(ensemble_json))
        with pytest.raises(CheckpointError, match=r"ensemble.json: member 0: checkpoint .* resolves outside the run"):
            load_trained_ensemble(run)
    ensemble_json["members"][0]["checkpoint"] = "member_0/./best.pt"  # inside: still loads
    (run / "ensemble.json").write_text(json.dumps(ensemble_json))
    assert len(load_trained_ensemble(run).models) == 1
    # resume from a last.pt whose weights went NaN: the checkpoint is named, not the store
    last = run / "member_0" / "last.pt"
    blob = torch.load(last, weights_only=True)
    key = next(iter(blob["state_dict"]))
    blob["state_dict"][key].view(-1)[0] = float("nan")
    torch.save(blob, last)
    with pytest.raises(CheckpointError, match=rf"last\.pt: weights {key!r} hold 1 non-finite .* cannot resume"):
        train_ensemble(store, run, config=_cfg(epochs=2, ensemble=1), resume=True, show_progress=False)
