"""The scoring export (scoring_weights.npz): the torch-free flat form scores as the torch forms, the export is
written once, found again, rebuilt when stale or damaged, falls back to the user cache for a read-only run,
and a CPU predict with it imports no torch (nor trimesh, zarr, dask, matplotlib, scipy.spatial, or Open3D's plotly/dash
viewer)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gtg_data.errors import GtgDataError
from gtg_data.formats import SCORING_WEIGHTS
from gtg_data.model import Ensemble, save_checkpoint
from gtg_data.model import export as export_mod
from gtg_data.model.export import EXPORT_FILE, ScoringWeights, load_scoring_weights, read_export, write_export
from gtg_data.model.scorer import GraphScorer, ScoringPlan
from gtg_data.testing.graphs import random_csr, torch_single_thread
from gtg_data.testing.models import calibrated_members

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(autouse=True)
def _one_thread():
    with torch_single_thread():
        yield


def _run(folder: Path, models) -> Path:
    """A training run folder as `gtg-data train` leaves it (checkpoints + ensemble.json), without training."""
    from gtg_data.formats import ENSEMBLE

    folder.mkdir(parents=True, exist_ok=True)
    members = []
    for i, m in enumerate(models):
        save_checkpoint(folder / f"member_{i}" / "best.pt", m)
        members.append({"index": i, "checkpoint": f"member_{i}/best.pt", "num_parameters": m.num_parameters()})
    (folder / "ensemble.json").write_text(json.dumps({"format": ENSEMBLE.name, "version": ENSEMBLE.version,
                                                     "architecture": models[0].arch(), "members": members}))
    return folder


def _plain(models, csr):
    return GraphScorer(Ensemble(models).eval(), device="cpu", plan=ScoringPlan(form="plain", batch_size=16)).score(csr)


@pytest.mark.parametrize("cfg", [{}, {"hidden": 16, "relu_after_last_conv": True, "num_convs": 2}])
def test_exported_weights_score_as_the_torch_forms(tmp_path, cfg):
    models = calibrated_members(**cfg)
    csr = random_csr(40, seed=3, min_nodes=10, max_nodes=140)
    weights = ScoringWeights.from_ensemble(Ensemble(models))
    write_export(tmp_path / EXPORT_FILE, weights, [{"index": i, "checkpoint": "x", "sha256": "0"} for i in range(3)])
    meta, back = read_export(tmp_path / EXPORT_FILE)
    assert (meta["format"], meta["version"]) == (SCORING_WEIGHTS.name, SCORING_WEIGHTS.version)
    ref = _plain(models, csr)
    for bs in (7, 64):
        got = GraphScorer(back, device="cpu", plan=ScoringPlan(form="flat", batch_size=bs)).score(csr)
        assert got.dtype == np.float32
        assert float(np.abs(got - ref).max()) < 5e-6
    fused = GraphScorer(Ensemble(models).eval(), device="cpu", plan=ScoringPlan(form="fused", batch_size=16)).score(csr)
    assert float(np.abs(got - fused).max()) < 5e-6
    with pytest.raises(ValueError, match="torch Ensemble"):
        GraphScorer(back, device="cpu", plan=ScoringPlan(form="fused", batch_size=16))


def test_export_is_written_once_and_rebuilt_when_stale_or_damaged(tmp_path, monkeypatch, caplog):
    models = calibrated_members(2)
    run = _run(tmp_path / "run", models)
    csr = random_csr(12, seed=1, min_nodes=20, max_nodes=100)
    w = load_scoring_weights(run)
    assert (run / EXPORT_FILE).is_file() and w.indices == [0, 1]
    first = GraphScorer(w, device="cpu", plan=ScoringPlan(form="flat", batch_size=8)).score(csr)
    np.testing.assert_allclose(first, _plain(models, csr), rtol=1e-5, atol=5e-6)

    def no_export(*a, **k):
        raise AssertionError("exported again although the export is current")

    monkeypatch.setattr(export_mod, "export_run", no_export)
    assert load_scoring_weights(run, members=[1]).indices == [1]
    monkeypatch.undo()

    other = calibrated_members(1, seed=5)[0]  # member 1 retrained: its checkpoint's hash changes, the export is stale
    save_checkpoint(run / "member_1" / "best.pt", other)
    w = load_scoring_weights(run, members=[1])
    got = GraphScorer(w, device="cpu", plan=ScoringPlan(form="flat", batch_size=8)).score(csr)
    np.testing.assert_allclose(got, _plain([other], csr), rtol=1e-5, atol=5e-6)

    (run / EXPORT_FILE).write_bytes(b"not a zip")  # damaged: a warning naming it, then rebuilt
    assert load_scoring_weights(run).indices == [0, 1]
    assert "not a readable scoring export" in caplog.text
    with pytest.raises(GtgDataError, match="no member"):
        load_scoring_weights(run, members=[7])


def test_a_read_only_run_gets_its_export_in_the_user_cache(tmp_path, monkeypatch):
    run = _run(tmp_path / "run", calibrated_members(1))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    monkeypatch.setattr(export_mod.os, "access", lambda path, mode: False)  # the run folder is not writable
    load_scoring_weights(run)
    assert not (run / EXPORT_FILE).exists()
    cached = export_mod.cached_export_path(run)
    assert cached.is_file() and cached.is_relative_to(tmp_path / "cache")
    monkeypatch.setattr(export_mod, "export_run", lambda *a, **k: pytest.fail("the cached export was not found"))
    assert load_scoring_weights(run).indices == [0]


def _box_cloud(seed=0):
    """A 6 cm box on a table, seen from above (camera frame, metres)."""
    rng = np.random.default_rng(seed)
    table = np.c_[rng.uniform(-0.15, 0.15, (6000, 2)), np.full(6000, 0.60)]
    top = np.c_[rng.uniform(-0.03, 0.03, (1500, 2)), np.full(1500, 0.54)]
    sides = [np.c_[np.full(800, x), rng.uniform(-0.03, 0.03, 800), rng.uniform(0.54, 0.60, 800)] for x in (-0.03, 0.03)]
    return np.concatenate([table, top, *sides]).astype(np.float32)


def test_cpu_predict_with_the_export_imports_no_torch(tmp_path):
    models = calibrated_members(2, hidden=16)
    run = _run(tmp_path / "run", models)
    load_scoring_weights(run)  # the export, as `gtg-data train` leaves it
    cloud = tmp_path / "cloud.npy"
    np.save(cloud, _box_cloud())
    code = f"""
import json, sys
import gtg_data.model.scorer as scorer
scorer.PROBE_GRAPHS = 16  # the first-use measurement, kept short
from gtg_data.cli.main import main
rc = main(["predict", "--model", {str(run)!r}, "--cloud", {str(cloud)!r}, "--camera", "realsense",
           "--dump", {str(tmp_path / 'dump')!r}, "--plot-top", "0", "--device", "cpu", "--threads", "1"])
from gtg_data.predict import Predictor
p = Predictor({str(run)!r}, device="cpu")
print(json.dumps({{"rc": rc, "form": p.describe()["form"],
                  "heavy": [m for m in ("torch", "trimesh", "zarr", "dask", "matplotlib", "dash", "plotly", "scipy.spatial")
                            if m in sys.modules], "open3d": "open3d" in sys.modules}}))
"""
    env = {**os.environ, "PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""),
           "GTG_DATA_SCORING_CACHE": str(tmp_path / "scoring.json")}
    env.pop("GTG_DATA_SCORING", None)  # the plan measured (flat only on the CPU) and cached, torch-free
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    out = json.loads(res.stdout.strip().splitlines()[-1])
    assert out["rc"] == 0 and out["form"] == "flat", res.stderr[-3000:]
    assert out["heavy"] == [], f"imported {out['heavy']}"
    assert out["open3d"]  # the graphs' radius search: Open3D without its plotly/dash viewer (gtg_data.open3d_import)
    dump = np.load(tmp_path / "dump" / "scene_0000" / "realsense" / "0000.npy")
    assert len(dump) and np.isfinite(dump[:, 0]).all()


def test_batches_spread_over_threads_give_the_same_scores(monkeypatch):
    weights = ScoringWeights.from_ensemble(Ensemble(calibrated_members(2)))
    csr = random_csr(50, seed=4, min_nodes=10, max_nodes=140)
    sc = GraphScorer(weights, device="cpu", plan=ScoringPlan(form="flat", batch_size=8))
    monkeypatch.setattr(GraphScorer, "_threads", lambda self: 1)
    one = sc.score(csr)
    monkeypatch.setattr(GraphScorer, "_threads", lambda self: 3)  # 7 batches over 3 threads: bit-equal
    np.testing.assert_array_equal(sc.score(csr), one)
    # other batch boundaries: the same to float rounding (the BLAS's blocking follows the matrix sizes)
    np.testing.assert_allclose(sc.score(csr.slice(5, 30)), one[5:30], rtol=1e-5, atol=1e-7)
