"""Recipe parsing, hashes, unit enumeration/seeding and rerun planning of gtg_data.pipeline (no dask)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from gtg_data.config import tomllib
from gtg_data.errors import SchemaError
from gtg_data.ids import parse_ids
from gtg_data.labels import load_gripper
from gtg_data.pipeline import (
    PipelineConfig,
    Unit,
    config_from_recipe_dict,
    load_recipe,
    plan_units,
    unit_seed,
    with_overrides,
)
from gtg_data.pipeline.demo import demo_config, packaged_recipe_path, pipelines_dir
from gtg_data.pipeline.sink import Entry

PIPELINES = Path(__file__).resolve().parents[1] / "pipelines"


def test_paper_recipe_has_the_paper_settings():
    cfg = load_recipe(PIPELINES / "graspnet-gtg2.toml")
    assert cfg.load.scenes == tuple(range(100))
    assert cfg.load.frames == (0,)
    assert cfg.load.cameras == ("kinect", "realsense")
    assert len(cfg.load.units()) == 200
    assert cfg.candidates.nms_translation == pytest.approx(0.005)
    assert cfg.candidates.nms_rotation_deg == pytest.approx(1.0)
    assert cfg.candidates.use_inpainted and not cfg.candidates.cloud.remove_outliers
    assert (cfg.graph.max_inside, cfg.graph.max_outside, cfg.graph.k) == (70, 70, 5)
    assert cfg.label.gripper == "evaluator"
    # every value written out in the recipe is the dataclass default
    assert cfg.candidate_config_hash() == PipelineConfig().candidate_config_hash()
    assert cfg.label_config_hash() == PipelineConfig().label_config_hash()


def test_the_packaged_demo_recipe_is_pipelines_demo_toml():
    """One source: gtg_data/recipes/demo.toml (package data, so a wheel ships it) is pipelines/demo.toml."""
    assert pipelines_dir() == PIPELINES
    assert packaged_recipe_path("demo.toml").read_bytes() == (PIPELINES / "demo.toml").read_bytes()
    assert packaged_recipe_path("demo.toml").resolve() == (PIPELINES / "demo.toml").resolve()  # a link, not a copy
    pyproject = tomllib.loads((PIPELINES.parent / "pyproject.toml").read_text())
    assert "recipes/*.toml" in pyproject["tool"]["setuptools"]["package-data"]["gtg_data"]
    cfg = demo_config("/tmp/x", num_scenes=2, cameras="kinect")
    assert cfg.synth.enabled and cfg.synth.num_scenes == 2
    assert cfg.load.scenes == (0, 1) and cfg.load.cameras == ("kinect",)
    assert cfg.root == "/tmp/x/graspnet" and cfg.store == "/tmp/x/store.zarr"


def test_demo_recipe_without_a_checkout_reads_the_packaged_file(monkeypatch, tmp_path):
    import gtg_data.pipeline.demo as demo

    monkeypatch.setattr(demo, "pipelines_dir", lambda: tmp_path / "missing")
    cfg, source = demo.demo_recipe()
    assert source == str(packaged_recipe_path("demo.toml"))
    assert cfg == load_recipe(PIPELINES / "demo.toml")
    assert cfg.candidates.gpg.num_samples == 60 and cfg.synth.enabled


@pytest.mark.parametrize("recipe, needle", [
    ({"load": {"scene": "0-3"}}, "scene"),
    ({"candidates": {"gpg": {"num_sample": 10}}}, "num_sample"),
    ({"graph": {"kk": 3}}, "kk"),
    ({"label": {"mu": 1}}, "mu"),
    ({"stores": {}}, "stores"),
    ({"run": {"workers": -1}}, "workers"),
    ({"load": {"cameras": ["zed"]}}, "zed"),
    ({"load": {"scenes": "5-2"}}, "5-2"),
    ({"seed": "x"}, "seed"),
])
def test_bad_recipe_is_refused_naming_the_key(recipe, needle):
    with pytest.raises(SchemaError, match=needle):
        config_from_recipe_dict(recipe, "r.toml")


def test_missing_and_invalid_recipe_files(tmp_path):
    with pytest.raises(SchemaError, match="not found"):
        load_recipe(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[load\n")
    with pytest.raises(SchemaError, match="bad.toml"):
        load_recipe(bad)


def test_parse_ids():
    assert parse_ids("0-3,7,5-5") == (0, 1, 2, 3, 5, 7)
    assert parse_ids([3, "1-2", 3]) == (1, 2, 3)
    assert parse_ids(4) == (4,)
    for bad in ("a", "3-1", "", [], [-1], True, 1.5):
        with pytest.raises(ValueError):
            parse_ids(bad)


def test_units_are_canonically_ordered_and_seeds_are_per_unit():
    cfg = config_from_recipe_dict({"load": {"scenes": [3, 1], "cameras": ["realsense", "kinect"], "frames": "1,0"}})
    units = cfg.load.units()
    assert [u.key for u in units[:3]] == ["s0001_kinect_f0000", "s0001_kinect_f0001", "s0001_realsense_f0000"]
    assert units == sorted(units) and len(units) == 8
    seeds = {unit_seed(0, u) for u in units}
    assert len(seeds) == 8  # distinct per unit
    assert unit_seed(0, units[2]) == unit_seed(0, Unit(1, "realsense", 0))  # a pure function of its inputs
    assert unit_seed(1, units[2]) != unit_seed(0, units[2])


def test_hashes_split_candidate_and_label_settings(tmp_path):
    base = config_from_recipe_dict({})
    relabel = config_from_recipe_dict({"label": {"quantize": False}})
    regen = config_from_recipe_dict({"candidates": {"gpg": {"num_samples": 10}}})
    regraph = config_from_recipe_dict({"graph": {"k": 4}})
    grip = config_from_recipe_dict({"label": {"gripper": "full_body"}})
    noop = config_from_recipe_dict({"run": {"workers": 3}, "graph": {"batch_size": 7}, "load": {"scenes": "0-1"},
                                    "store": {"graph_chunk": 512, "graph_shard": 1024}})
    assert relabel.candidate_config_hash() == base.candidate_config_hash() != regen.candidate_config_hash()
    assert relabel.label_config_hash() != base.label_config_hash() == regen.label_config_hash()
    assert regraph.candidate_config_hash() != base.candidate_config_hash()
    assert grip.label.gripper == "full_body" and grip.label_config_hash() != base.label_config_hash()
    assert (noop.candidate_config_hash(), noop.label_config_hash()) == (base.candidate_config_hash(), base.label_config_hash())
    # a gripper file is hashed by content: same bytes under another name -> same hash
    evaluator = Path(load_gripper("evaluator").source).read_text()
    a, b = tmp_path / "a.toml", tmp_path / "b.toml"
    a.write_text(evaluator)
    b.write_text(evaluator)
    ha = config_from_recipe_dict({"label": {"gripper": str(a)}}).label_config_hash()
    assert ha == config_from_recipe_dict({"label": {"gripper": str(b)}}).label_config_hash() == base.label_config_hash()
    b.write_text(evaluator + "\n# edited\n")
    assert ha != config_from_recipe_dict({"label": {"gripper": str(b)}}).label_config_hash()
    # the older top-level spelling lands in the same place; two different values are refused
    assert config_from_recipe_dict({"gripper": "full_body"}).label == grip.label
    with pytest.raises(SchemaError, match="gripper given twice"):
        config_from_recipe_dict({"gripper": "full_body", "label": {"gripper": "baseline"}})


def test_gripper_is_resolved_once_and_hashed_as_used(tmp_path, monkeypatch):
    """A local file named like a built-in gripper does not shadow it, for the labels nor for the hash;
    the hash is the digest of the bytes the labels' Gripper was parsed from."""
    from gtg_data.labels.gripper import content_digest, resolve_gripper

    builtin = Path(load_gripper("evaluator").source)
    monkeypatch.chdir(tmp_path)
    (tmp_path / "evaluator").write_text(Path(load_gripper("full_body").source).read_text())
    assert resolve_gripper("evaluator") == builtin
    assert load_gripper("evaluator").name == "evaluator"
    cfg = config_from_recipe_dict({})
    assert cfg.label_config_hash() == cfg.label_config_hash(load_gripper("evaluator"))
    assert load_gripper("evaluator").digest == content_digest(builtin.read_bytes())
    local = config_from_recipe_dict({"label": {"gripper": "./evaluator"}})
    assert load_gripper("./evaluator").name == "full_body"
    assert local.label_config_hash() == config_from_recipe_dict({"label": {"gripper": "full_body"}}).label_config_hash()
    with pytest.raises(SchemaError, match="not found"):
        config_from_recipe_dict({"label": {"gripper": "nope.toml"}}).label_config_hash()


def test_overrides():
    cfg = with_overrides(PipelineConfig(), root="R", store="memory://s", scenes="4-5", cameras="kinect",
                         frames="2", workers=3, scheduler="tcp://127.0.0.1:1", gripper="full_body")
    assert cfg.label.gripper == "full_body" and cfg.label.mu_max == PipelineConfig().label.mu_max
    assert (cfg.root, cfg.store) == ("R", "memory://s")
    assert [u.key for u in cfg.load.units()] == ["s0004_kinect_f0002", "s0005_kinect_f0002"]
    assert (cfg.run.workers, cfg.run.scheduler) == (3, "tcp://127.0.0.1:1")
    assert dataclasses.replace(cfg).candidate_config_hash() == PipelineConfig().candidate_config_hash()


def test_plan_units():
    units = [Unit(0, "kinect", 0), Unit(1, "kinect", 0), Unit(2, "kinect", 0), Unit(3, "kinect", 0), Unit(4, "kinect", 0)]
    entries = {
        units[0].key: Entry(committed=True, candidate_config_hash="C", label_config_hash="L"),  # same -> skip
        units[1].key: Entry(committed=True, candidate_config_hash="C", label_config_hash="L2"),  # labels changed -> relabel
        units[2].key: Entry(committed=True, candidate_config_hash="C2", label_config_hash="L"),  # candidates changed -> build
        units[3].key: Entry(committed=False, candidate_config_hash="C", label_config_hash="L"),  # failed before -> build
    }
    plan = plan_units(units, entries, candidate_config_hash="C", label_config_hash="L")
    assert plan.skip == [units[0]] and plan.relabel == [units[1]]
    assert plan.build == [units[2], units[3], units[4]]
    forced = plan_units(units, entries, candidate_config_hash="C", label_config_hash="L", force=True)
    assert forced.build == units and not forced.skip and not forced.relabel


def test_failure_descriptions():
    from gtg_data.pipeline.runner import describe_failure

    class KilledWorker(Exception):
        pass

    assert describe_failure(ValueError("bad\nmore")) == "ValueError: bad"
    assert describe_failure(RuntimeError()) == "RuntimeError: (no message)"
    assert "worker process died" in describe_failure(KilledWorker("task x"))


def test_unknown_gripper_is_refused_before_any_work(tmp_path):
    from gtg_data.pipeline import run_pipeline

    cfg = config_from_recipe_dict({"root": str(tmp_path), "store": {"path": str(tmp_path / "s.zarr")},
                                   "gripper": "no_such_gripper"})
    with pytest.raises((SchemaError, ValueError), match="no_such_gripper"):
        run_pipeline(cfg)
    assert not (tmp_path / "s.zarr").exists()


def test_override_is_the_one_flag_to_config_mapping():
    from gtg_data.config import override

    base = PipelineConfig()
    cfg = override(base, {"seed": 7, "name": None, "run.workers": 3, "candidates.gpg.num_samples": 11})
    assert (cfg.seed, cfg.name, cfg.run.workers, cfg.candidates.gpg.num_samples) == (7, base.name, 3, 11)
    assert cfg.run.retries == base.run.retries and base.seed != 7  # a copy; the rest is kept
    assert override(base, {"seed": None}) is base
    with pytest.raises(ValueError, match="no field 'sede'"):
        override(base, {"sede": 3})
    with pytest.raises(ValueError, match="load.cameras"):  # the nested config's own validation runs
        override(base, {"load.cameras": "zed"})
