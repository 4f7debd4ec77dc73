"""`gtg-data mismatch` on the hand-built two-box root, on a 2-worker dask LocalCluster and without dask."""

from __future__ import annotations

import json

import numpy as np
import pyarrow.parquet as pq
import pytest

from gtg_data.cli.main import main
from gtg_data.ids import parse_ids
from gtg_data.testing.roots import build_root


def test_parse_ids_names_the_flag():
    assert parse_ids("0-2,5,1", "--scenes") == (0, 1, 2, 5)
    with pytest.raises(ValueError, match="--frames"):
        parse_ids("3-1", "--frames")
    with pytest.raises(ValueError, match="--scenes"):
        parse_ids("a", "--scenes")


def test_cli_dask_matches_in_process(tmp_path, capsys):
    root = build_root(tmp_path, frames=(0, 1))
    common = ["mismatch", "--root", str(root), "--scenes", "0", "--camera", "kinect", "--frames", "0-1",
              "--gripper", "full_body", "--sample", "30", "--seed", "1"]
    assert main([*common, "--out", str(tmp_path / "dask"), "--workers", "2"]) == 0
    out = capsys.readouterr().out
    assert "originally valid: 4, found colliding: 2 (50.0 %)" in out and "stem 2" in out
    assert main([*common, "--out", str(tmp_path / "local"), "--no-dask"]) == 0
    a, b = pq.read_table(tmp_path / "dask" / "mismatch.parquet"), pq.read_table(tmp_path / "local" / "mismatch.parquet")
    assert a.num_rows == 60  # 30 per scene x 2 frames
    for col in ("frame", "object_id", "point", "view", "angle", "depth", "cls", "part"):
        np.testing.assert_array_equal(a.column(col).to_numpy(zero_copy_only=False),
                                      b.column(col).to_numpy(zero_copy_only=False))
    sa = json.loads((tmp_path / "dask" / "summary.json").read_text())
    sb = json.loads((tmp_path / "local" / "summary.json").read_text())
    assert sa["confusion_detailed"] == sb["confusion_detailed"] and sa["units"] == 2


def test_cli_reports_bad_labels_from_a_worker(tmp_path, capsys):
    root = build_root(tmp_path, bad_scores_shape=True)
    rc = main(["mismatch", "--root", str(root), "--scenes", "0", "--out", str(tmp_path / "o"), "--workers", "1",
               "--gripper", "evaluator"])
    assert rc == 2
    err = capsys.readouterr().err
    assert "001_labels.npz" in err and "(2, 299, 12, 4)" in err


def test_cli_bad_gripper_and_camera(tmp_path, capsys):
    root = build_root(tmp_path)
    bad = tmp_path / "g.toml"
    bad.write_text("name = 3\n")
    assert main(["mismatch", "--root", str(root), "--scenes", "0", "--out", str(tmp_path / "o"),
                 "--gripper", str(bad), "--no-dask"]) == 2
    assert "g.toml" in capsys.readouterr().err
    assert main(["mismatch", "--root", str(root), "--scenes", "0", "--out", str(tmp_path / "o"),
                 "--camera", "webcam", "--no-dask"]) == 2
    assert "webcam" in capsys.readouterr().err


def test_runs_on_an_existing_scheduler_from_the_environment(tmp_path, monkeypatch):
    import logging

    from distributed import LocalCluster

    from gtg_data.analysis import MismatchConfig, run_mismatch

    root = build_root(tmp_path)
    with LocalCluster(n_workers=1, processes=True, threads_per_worker=1, dashboard_address=None,
                      scheduler_kwargs={"dashboard": False}, silence_logs=logging.ERROR) as cluster:
        monkeypatch.setenv("DASK_SCHEDULER_ADDRESS", cluster.scheduler_address)
        # workers=None would mean "in this process", but a scheduler in the environment takes precedence
        s = run_mismatch(root, [0], tmp_path / "out", gripper="full_body",
                         config=MismatchConfig(sample=0, sampling="valid"), workers=None)
    assert s["grasps"] == 2 and s["originally_valid"]["colliding_by_part"] == {"stem": 1}
