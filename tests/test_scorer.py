"""Scoring forms (plain, fused, flat) give the Ensemble's scores; the flat form's kernels equal their NumPy
references; the plan is measured once, cached, and overridable."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from gtg_data.errors import GtgDataError
from gtg_data.graphs.csr import CSRGraphs, densify
from gtg_data.model import Ensemble
from gtg_data.model import scorer as scorer_mod
from gtg_data.model.flat import (
    FlatEnsemble,
    bias_act,
    bias_act_reference,
    ew_max_pool,
    ew_max_pool_reference,
    flat_batch,
    flat_neighbours_np,
    gather_max_cat,
    gather_max_cat_reference,
)
from gtg_data.model.net import flat_neighbours
from gtg_data.model.scorer import GraphScorer, ScoringPlan, choose_plan
from gtg_data.testing.graphs import random_csr, torch_single_thread
from gtg_data.testing.models import calibrated_members


@pytest.fixture(autouse=True)
def _one_thread():
    with torch_single_thread():
        yield


def _ensemble(members=3, seed=0, **cfg):
    return Ensemble(calibrated_members(members, seed=seed, **cfg)).eval()


def _with_empty_graph(csr: CSRGraphs) -> CSRGraphs:
    empty = CSRGraphs(node_xyz=np.zeros((0, 3), np.float32), node_region=np.zeros(0, np.uint8), nbr=np.zeros((0, csr.k), np.uint8), node_ptr=[0, 0])
    return CSRGraphs.concat([csr.slice(0, 3), empty, csr.slice(3, len(csr))])


def _reference_scores(ens, csr, inside_only=False):
    b = {k: torch.from_numpy(v) for k, v in densify(csr, max_nodes=140, inside_only=inside_only).items()}
    with torch.no_grad():
        return ens(b["x"], b["nbr"], b["mask"]).numpy()


@pytest.mark.parametrize("relu", [False, True])
def test_gather_max_cat_equals_reference(relu):
    rng = np.random.default_rng(0)
    h = rng.normal(size=(200, 24)).astype(np.float32)
    bias = rng.normal(size=24).astype(np.float32)
    idx = rng.integers(0, 200, (200, 5)).astype(np.int64)
    h[rng.random(h.shape) < 0.05] = 0.0  # ties between neighbours, zeros through the ReLU
    out = np.full((200, 48), np.nan, np.float32)  # every element must be written
    gather_max_cat(h, bias, idx, relu, out)
    ref = gather_max_cat_reference(h, bias, idx, relu)
    np.testing.assert_array_equal(out, ref)
    assert (out.view(np.int32) == ref.view(np.int32)).all()  # the same bits (the scores stay bit-identical)


@pytest.mark.parametrize("relu", [False, True])
def test_bias_act_equals_reference(relu):
    rng = np.random.default_rng(3)
    h = rng.normal(size=(70, 24)).astype(np.float32)
    bias = rng.normal(size=24).astype(np.float32)
    ref = bias_act_reference(h, bias, relu)
    bias_act(h, bias, relu)
    np.testing.assert_array_equal(h, ref)


def test_ew_max_pool_equals_reference_with_an_empty_graph():
    rng = np.random.default_rng(1)
    h = rng.normal(size=(50, 16)).astype(np.float32)
    ab = rng.normal(size=(50, 32)).astype(np.float32)
    bias = rng.normal(size=32).astype(np.float32)
    ptr = np.array([0, 10, 10, 31, 50], np.int64)  # graph 1 has no nodes: pools to zeros
    out = np.empty((4, 16), np.float32)
    ew_max_pool(ab, bias, h, ptr, out)
    ref = ew_max_pool_reference(ab, bias, h, ptr)
    np.testing.assert_array_equal(out, ref)
    assert not out[1].any()


@pytest.mark.parametrize("inside_only", [False, True])
def test_flat_batch_holds_the_dense_batch_real_nodes(inside_only):
    csr = _with_empty_graph(random_csr(9, seed=2, min_nodes=8, max_nodes=60))
    d = densify(csr, max_nodes=140, inside_only=inside_only)
    mask = torch.from_numpy(d["mask"])
    pos, idx = flat_neighbours(torch.from_numpy(d["nbr"]), mask)
    fb = flat_batch(csr, max_nodes=140, inside_only=inside_only)
    np.testing.assert_array_equal(fb["x"], d["x"].reshape(-1, 5)[pos.numpy()])
    np.testing.assert_array_equal(fb["idx"], idx.numpy())
    np.testing.assert_array_equal(np.diff(fb["ptr"]), d["mask"].sum(1))
    pos_np, idx_np = flat_neighbours_np(d["nbr"], d["mask"])  # the NumPy form of the torch helper
    np.testing.assert_array_equal(pos_np, pos.numpy())
    np.testing.assert_array_equal(idx_np, idx.numpy())


def test_flat_batch_refuses_oversized_graphs():
    with pytest.raises(ValueError, match="max_nodes=30"):
        flat_batch(random_csr(4, seed=0, min_nodes=40, max_nodes=60), max_nodes=30)


@pytest.mark.parametrize("cfg", [{}, {"hidden": 16, "relu_after_last_conv": True, "num_convs": 2}])
def test_every_form_gives_the_ensemble_scores(cfg):
    ens = _ensemble(**cfg)
    csr = _with_empty_graph(random_csr(40, seed=3, min_nodes=10, max_nodes=140))
    ref = _reference_scores(ens, csr)
    for form in ("plain", "fused", "flat"):
        got = GraphScorer(ens, device="cpu", plan=ScoringPlan(form=form, batch_size=16)).score(csr)
        assert got.dtype == np.float32 and got.shape == (len(csr),)
        np.testing.assert_allclose(got, ref, rtol=1e-5, atol=2e-6, err_msg=form)


def test_flat_form_scores_inside_only_as_the_dense_model():
    ens = _ensemble(2)
    csr = random_csr(20, seed=4, min_nodes=20, max_nodes=100)
    got = GraphScorer(ens, device="cpu", plan=ScoringPlan(form="flat", batch_size=7)).score(csr, inside_only=True)
    np.testing.assert_allclose(got, _reference_scores(ens, csr, inside_only=True), rtol=1e-5, atol=2e-6)


def test_flat_form_refuses_non_finite_scores():
    ens = _ensemble(2)
    with torch.no_grad():
        ens.models[1].pred_out.bias.fill_(float("nan"))
    with pytest.raises(GtgDataError, match="non-finite"):
        GraphScorer(ens, device="cpu", plan=ScoringPlan(form="flat", batch_size=8)).score(random_csr(5, seed=0))


def test_flat_form_copies_the_weights():
    ens = _ensemble(1)
    flat = FlatEnsemble(ens)
    csr = random_csr(6, seed=5)
    before = flat(flat_batch(csr)).copy()
    with torch.no_grad():
        ens.models[0].pred_out.bias.add_(1.0)
    np.testing.assert_array_equal(flat(flat_batch(csr)), before)


def test_plan_is_measured_once_cached_and_reused(tmp_path, monkeypatch):
    cache = tmp_path / "scoring.json"
    monkeypatch.delenv("GTG_DATA_SCORING", raising=False)
    monkeypatch.setenv("GTG_DATA_SCORING_CACHE", str(cache))
    monkeypatch.setattr(scorer_mod, "_MEMO", {})
    monkeypatch.setattr(scorer_mod, "TRIALS", {"cpu": (("flat", 16), ("plain", 16))})
    monkeypatch.setattr(scorer_mod, "PROBE_GRAPHS", 32)
    ens = _ensemble(2)
    plan = choose_plan(ens, "cpu")
    entry = json.loads(cache.read_text())[scorer_mod.plan_key(ens, torch.device("cpu"))]
    assert (entry["form"], entry["batch_size"]) == (plan.form, plan.batch_size)
    assert set(entry["graphs_per_s"]) == {"flat:16", "plain:16"}

    def no_measuring(*a, **k):
        raise AssertionError("measured again although the plan is cached")

    monkeypatch.setattr(scorer_mod, "measure", no_measuring)
    monkeypatch.setattr(scorer_mod, "_MEMO", {})  # a new process: reads the file
    assert choose_plan(ens, "cpu") == plan
    assert choose_plan(ens, "cpu", batch_size=5) == ScoringPlan(form=plan.form, batch_size=5)  # a given batch size wins
    assert choose_plan(ens, "cpu", form="fused", batch_size=9) == ScoringPlan(form="fused", batch_size=9)


def test_plan_from_the_environment(monkeypatch):
    monkeypatch.setenv("GTG_DATA_SCORING", "plain:48")
    assert choose_plan(_ensemble(1), "cpu") == ScoringPlan(form="plain", batch_size=48)
    monkeypatch.setenv("GTG_DATA_SCORING", "quick")
    with pytest.raises(ValueError, match="GTG_DATA_SCORING"):
        choose_plan(_ensemble(1), "cpu")


def test_damaged_cache_is_measured_again(tmp_path, monkeypatch):
    cache = tmp_path / "scoring.json"
    cache.write_text("{not json")
    monkeypatch.delenv("GTG_DATA_SCORING", raising=False)
    monkeypatch.setenv("GTG_DATA_SCORING_CACHE", str(cache))
    monkeypatch.setattr(scorer_mod, "_MEMO", {})
    monkeypatch.setattr(scorer_mod, "TRIALS", {"cpu": (("flat", 8),)})
    monkeypatch.setattr(scorer_mod, "PROBE_GRAPHS", 16)
    assert choose_plan(_ensemble(1), "cpu") == ScoringPlan(form="flat", batch_size=8)
    assert json.loads(cache.read_text())


@pytest.mark.cuda
@pytest.mark.parametrize("form", ["fused", "plain"])
def test_cuda_scoring_equals_cpu(form):
    ens = _ensemble(3)
    csr = _with_empty_graph(random_csr(50, seed=6, min_nodes=10, max_nodes=140))
    ref = GraphScorer(ens, device="cpu", plan=ScoringPlan(form="plain", batch_size=64)).score(csr)
    got = GraphScorer(ens.to("cuda"), device="cuda", plan=ScoringPlan(form=form, batch_size=32)).score(csr)
    np.testing.assert_allclose(got, ref, rtol=1e-4, atol=1e-5)


@pytest.mark.cuda
def test_cuda_flat_request_falls_back_to_fused():
    ens = _ensemble(2).to("cuda")
    s = GraphScorer(ens, device="cuda", plan=ScoringPlan(form="flat", batch_size=16))
    assert s.plan.form == "fused"
    assert s.score(random_csr(10, seed=1)).shape == (10,)
