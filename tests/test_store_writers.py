"""Writer safety: a refused writer writes nothing, concurrent creators get the lock message, label fields of
gtg_meta.json follow the labels, and a relabel-only run does not claim to have written graphs."""

from __future__ import annotations

import json

import pytest

from gtg_data.errors import StoreError
from gtg_data.pipeline.summary import RunSummary
from gtg_data.pipeline.tasks import UnitReport
from gtg_data.store import StoreWriter
from gtg_data.store.format.fs import StoreFS
from gtg_data.store.format.lock import StoreLock


def test_refused_writer_writes_nothing(tmp_path):
    url = tmp_path / "s.zarr"
    holder = StoreWriter(url, pipeline_config={"seed": 0}, gripper="evaluator")
    holder.acquire_lock(heartbeat=False)
    before = (url / "gtg_meta.json").read_bytes()
    intruder = StoreWriter(url, pipeline_config={"seed": 1}, gripper="baseline", allow_config_change=True)
    with pytest.raises(StoreError, match="locked by a live writer"):
        intruder.acquire_lock(heartbeat=False)
    assert (url / "gtg_meta.json").read_bytes() == before  # neither its config hash nor its gripper
    holder.release_lock()
    meta = json.loads((url / "gtg_meta.json").read_text())
    assert meta["pipeline_config"] == {"seed": 0} and meta["gripper"] == "evaluator"


def test_second_creator_is_told_who_holds_the_lock(tmp_path):
    url = tmp_path / "new.zarr"
    creator = StoreLock(StoreFS(str(url)), run_id="creator-run")
    creator.acquire(heartbeat=False)  # a writer in the middle of creating the store: only lock.json exists
    try:
        with pytest.raises(StoreError, match="locked by a live writer: run creator-run"):
            StoreWriter(url, pipeline_config={"seed": 0})
    finally:
        creator.release()
    StoreWriter(url, pipeline_config={"seed": 0})  # once released, creating works
    assert (url / "gtg_meta.json").is_file() and not (url / "lock.json").exists()
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "notes.txt").write_text("mine")
    with pytest.raises(StoreError, match="not a gtg-data store"):
        StoreWriter(tmp_path / "junk")


def test_label_fields_follow_the_labels(tmp_path):
    url = tmp_path / "s.zarr"
    StoreWriter(url, pipeline_config={"label": "a"}, gripper="evaluator")
    relabel = StoreWriter(url, pipeline_config={"label": "b"}, gripper="baseline", allow_config_change=True)
    with relabel:
        pass
    meta = json.loads((url / "gtg_meta.json").read_text())
    assert meta["gripper"] == "baseline" and meta["pipeline_config"] == {"label": "b"}


def test_relabel_only_summary_writes_no_graphs():
    r = UnitReport(key="s0000_kinect_f0000", scene=0, camera="kinect", frame=0, action="relabelled", num_graphs=2047,
                   class_counts=(2000, 40, 7), seconds={"labels": 1.0})
    text = RunSummary(store="x", units=1, reports=[r]).format()
    assert "graphs written this run: 0; labels rewritten for 2047 stored graphs" in text


def test_summary_hints_at_the_unit_flags_when_units_are_not_on_disk():
    failures = {
        "s0000_realsense_f0000": "GraspNetFormatError: /r/scenes/scene_0000/realsense: camera folder 'realsense' of "
                                 "scene 0 not found",
        "s0001_kinect_f0000": "GraspNetFormatError: /r/scenes/scene_0001: scene 1 not found on disk",
        "s0000_kinect_f0003": "GraspNetFormatError: /r/scenes/scene_0000/kinect/depth/0003.png: frame 3 of scene 0 "
                              "kinect not found",
        "s0000_kinect_f0001": "GraspNetFormatError: /r/scenes/scene_0000/kinect/meta/0001.mat: file is corrupt",
    }
    text = RunSummary(store="x", units=5, failures=failures).format()
    hint = text.splitlines()[-1]
    assert hint.startswith("hint: 3 of the 4 failed units are not on disk") and "--scenes/--cameras/--frames" in hint
    corrupt_only = RunSummary(store="x", units=2, failures={"s0000_kinect_f0001": failures["s0000_kinect_f0001"]})
    assert "hint:" not in corrupt_only.format()  # a damaged file is not a recipe/root mismatch
