"""Model outputs and arguments: non-finite weights are refused on load, non-finite scores on output (naming
the member), `--model` pointing at a checkpoint says what it expects, recipe values of the wrong type name
the key."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from gtg_data.errors import GtgDataError, SchemaError
from gtg_data.model import Ensemble, GtGNet, GtGNetConfig
from gtg_data.model.checkpoint import CheckpointError, load_ensemble, load_model, save_checkpoint
from gtg_data.pipeline import config_from_recipe_dict
from gtg_data.train import read_ensemble_json

SMALL = GtGNetConfig(hidden=8, predictor=(8, 4))


def batch(n=6, seed=0):
    g = torch.Generator().manual_seed(seed)
    x = torch.rand(n, 140, 5, generator=g)
    return {"x": x, "nbr": torch.randint(0, 140, (n, 140, 5), generator=g), "mask": torch.ones(n, 140, dtype=torch.bool)}


def test_non_finite_weights_are_refused_on_load(tmp_path):
    torch.manual_seed(0)
    model = GtGNet(SMALL)
    save_checkpoint(tmp_path / "good.pt", model)
    assert load_model(tmp_path / "good.pt").arch() == model.arch()
    with torch.no_grad():
        next(model.parameters()).view(-1)[3] = float("nan")
    save_checkpoint(tmp_path / "bad.pt", model)
    with pytest.raises(CheckpointError, match="non-finite") as err:
        load_ensemble([tmp_path / "good.pt", tmp_path / "bad.pt"])
    assert "bad.pt" in str(err.value)


def test_non_finite_scores_name_the_member(tmp_path):
    torch.manual_seed(0)
    good, broken = GtGNet(SMALL), GtGNet(SMALL)
    ens = Ensemble([good, broken])
    ens.sources = ["member_0: a/best.pt", "member_1: b/best.pt"]
    assert np.isfinite(ens.score_batches([batch()]).numpy()).all()
    with torch.no_grad():
        for p in broken.parameters():
            p.fill_(float("inf"))
    with pytest.raises(GtgDataError, match=r"member 1 \(member_1: b/best.pt\).*non-finite"):
        ens.score_batches([batch()])


def test_model_argument_pointing_at_a_checkpoint(tmp_path):
    save_checkpoint(tmp_path / "best.pt", GtGNet(SMALL))
    with pytest.raises(GtgDataError, match="--model expects a training run folder") as err:
        read_ensemble_json(tmp_path / "best.pt")
    assert "utf-8" not in str(err.value) and "checkpoint" in str(err.value)


@pytest.mark.parametrize("table, key, value, want", [
    ("graph", "k", "five", "an integer"), ("run", "retries", 1.5, "an integer"),
    ("label", "quantize", "yes", "a boolean"), ("store", "codec", 3, "a string"),
])
def test_recipe_types_are_checked_on_load(table, key, value, want):
    with pytest.raises(SchemaError) as err:
        config_from_recipe_dict({table: {key: value}}, "r.toml")
    msg = str(err.value)
    assert msg.startswith("r.toml") and repr(key) in msg and want in msg and repr(value) in msg
