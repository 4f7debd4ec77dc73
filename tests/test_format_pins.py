"""Pins of what a refactor must not change: the shipped recipes' hashes and the store's on-disk format.

The values were recorded at store format 2.2. A change here means every existing store rebuilds (hashes) or
cannot be read by older releases (format): bump the format version and write a migration instead of
editing a pin.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest

from gtg_data.pipeline import config_from_recipe_dict, run_pipeline
from gtg_data.pipeline.config import load_recipe
from gtg_data.testing.pipeline import FAKE_STAGES, fake_recipe, make_fake_root, store_content_hash

RECIPES = Path(__file__).resolve().parents[1] / "pipelines"

# (candidate hash, label hash) of each shipped recipe
RECIPE_HASHES = {
    "demo.toml": ("07a34b9542a7085b", "9e304387e8206046"),
    "graspnet-gtg2.toml": ("063f776263910022", "9e304387e8206046"),
}
FAKE_HASHES = ("7ad22471bc9da29d", "b7694ea463af30b2")
FAKE_CONTENT = "aac50accac978e133fefd880738822e9fe3534cfba30fa15bfc3746dfe1defd8"
_UNIT_LAYOUT = "cbe4e6e4f8623cf2"  # sha256 of the sorted file names of one unit
META_KEYS = ['checksum', 'class_counts', 'code_version', 'config_hash', 'counts', 'created', 'files', 'finalized',
             'format', 'format_version', 'graph', 'gripper', 'label_inputs', 'layout', 'pipeline_config', 'source',
             'updated']
RECORD_KEYS = ['camera', 'candidate_hash', 'class_counts', 'code_version', 'config_hashes', 'error',
               'extra_columns', 'files', 'format_version', 'frame', 'host', 'index_part', 'key', 'label_hash',
               'num_graphs', 'num_nodes', 'partial_stats', 'pid', 'relabelled', 'run_id', 'scene', 'status',
               'stored_bytes', 'timings', 'traceback', 'written']


@pytest.mark.parametrize("name", sorted(RECIPE_HASHES))
def test_shipped_recipe_hashes_are_unchanged(name):
    cfg = load_recipe(RECIPES / name)
    assert (cfg.candidate_config_hash(), cfg.label_config_hash()) == RECIPE_HASHES[name]


def test_every_shipped_recipe_is_pinned():
    assert sorted(p.name for p in RECIPES.glob("*.toml")) == sorted(RECIPE_HASHES)


@pytest.fixture(scope="module")
def fake_store(tmp_path_factory):
    d = tmp_path_factory.mktemp("pins")
    root = make_fake_root(d / "root")
    store = d / "store.zarr"
    cfg = config_from_recipe_dict(fake_recipe(root, store))
    summary = run_pipeline(cfg, stages=FAKE_STAGES, show_progress=False)
    assert summary.ok, summary.format()
    return cfg, store


def test_store_format_is_unchanged(fake_store):
    cfg, store = fake_store
    assert (cfg.candidate_config_hash(), cfg.label_config_hash()) == FAKE_HASHES
    assert store_content_hash(store) == FAKE_CONTENT
    meta = json.loads((store / "gtg_meta.json").read_text())
    assert (meta["format"], meta["format_version"]) == ("gtg-data-store", "2.2")
    assert sorted(meta) == META_KEYS
    record = json.loads((store / "manifest" / "s0000_kinect_f0000.json").read_text())
    assert sorted(record) == RECORD_KEYS
    files = sorted(str(f.relative_to(store)) for f in store.rglob("*") if f.is_file())
    assert len(files) == 647
    top = sorted({f.split("/")[0] for f in files})
    assert top == ["columns", "gtg_meta.json", "index", "manifest", "manifest.parquet", "stats.json", "units", "zarr.json"]
    unit = sorted(f.split("/", 2)[2] for f in files if f.startswith("units/s0000_kinect_f0000/"))
    assert hashlib.sha256("\n".join(unit).encode()).hexdigest()[:16] == _UNIT_LAYOUT
