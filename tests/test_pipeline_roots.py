"""The pipeline never writes into a root it reads: synthesis only into a folder of its own, asked for with
--synth-out (or the demo's out folder); a missing --root is an error before any cluster starts."""

from __future__ import annotations

from pathlib import Path

import pytest

import gtg_data.pipeline.runner as runner
from gtg_data.cli.main import main
from gtg_data.errors import GraspNetFormatError
from gtg_data.pipeline import load_recipe, with_overrides
from gtg_data.pipeline.demo import demo_config

PIPELINES = Path(__file__).resolve().parents[1] / "pipelines"


@pytest.fixture(autouse=True)
def no_cluster(monkeypatch):
    def refuse(*a, **k):
        raise AssertionError("a cluster was started")

    monkeypatch.setattr("gtg_data.cluster.dask_client", refuse)  # the one place a cluster starts (fanout)
    monkeypatch.setattr("gtg_data.synth.synthesize", lambda *a, **k: (_ for _ in ()).throw(
        AssertionError("synthesis ran")))


def user_root(tmp_path):
    root = tmp_path / "mine"
    (root / "scenes" / "scene_0000").mkdir(parents=True)
    (root / "models" / "000").mkdir(parents=True)
    (root / "models" / "000" / "nontextured.ply").write_text("my own mesh")
    return root


def snapshot(root: Path):
    return sorted(str(p.relative_to(root)) for p in root.rglob("*"))


def test_demo_recipe_with_a_user_root_refuses_to_synthesize_into_it(tmp_path, capsys):
    root = user_root(tmp_path)
    before = snapshot(root)
    rc = main(["run", str(PIPELINES / "demo.toml"), "--root", str(root), "--store", str(tmp_path / "s.zarr")])
    assert rc == 2
    err = capsys.readouterr().err
    assert "--synth-out" in err and "--no-synth" in err and str(root) in err
    assert snapshot(root) == before and not (tmp_path / "s.zarr").exists()


@pytest.mark.parametrize("recipe", ["demo.toml", "graspnet-gtg2.toml"])
def test_nonexistent_root_fails_before_a_cluster(tmp_path, capsys, recipe):
    missing = tmp_path / "typo"
    extra = ["--no-synth"] if recipe == "demo.toml" else []
    rc = main(["run", str(PIPELINES / recipe), "--root", str(missing), "--store", str(tmp_path / "s.zarr"), *extra])
    assert rc == 2
    err = capsys.readouterr().err
    assert str(missing) in err and "does not exist" in err
    assert not missing.exists() and not (tmp_path / "s.zarr").exists()


def test_synth_out_must_be_new_or_its_own(tmp_path):
    cfg = with_overrides(load_recipe(PIPELINES / "demo.toml"), store=tmp_path / "s.zarr",
                         synth_out=user_root(tmp_path))
    with pytest.raises(GraspNetFormatError, match="not written by gtg-data synth"):
        runner.run_pipeline(cfg)
    cfg = with_overrides(load_recipe(PIPELINES / "demo.toml"), store=tmp_path / "s.zarr", root=tmp_path / "a",
                         synth_out=tmp_path / "b")
    with pytest.raises(ValueError, match="differ"):
        runner.run_pipeline(cfg)
    fresh = runner.resolve_root(with_overrides(load_recipe(PIPELINES / "demo.toml"), synth_out=tmp_path / "new"))
    assert fresh.root == str(tmp_path / "new") and fresh.synth.enabled
    demo = runner.resolve_root(demo_config(tmp_path / "demo"))  # the demo synthesizes into its own out folder
    assert demo.root == str(tmp_path / "demo" / "graspnet")
    assert not runner.resolve_root(with_overrides(load_recipe(PIPELINES / "demo.toml"), root=user_root(tmp_path / "x"),
                                                  no_synth=True)).synth.enabled
