"""`gtg-data info`: summary text, JSON statistics, histogram PNG, lock breaking, clear errors."""

from __future__ import annotations

import json

import numpy as np

from gtg_data.cli.main import main
from gtg_data.store import Store, StoreWriter, read_lock
from gtg_data.testing.graphs import fill_store


def test_info_summary_histogram_and_json(tmp_path, capsys):
    url = str(tmp_path / "s")
    w, _ = fill_store(url)
    w.write_failure((9, "kinect", 0), "RuntimeError: no points")
    w.finalize(show_progress=False)
    out_png = tmp_path / "hist.png"
    assert main(["info", url, "--histogram", str(out_png)]) == 0
    text = capsys.readouterr().out
    assert "5 committed, 1 failed" in text and "s0009_kinect_f0000: RuntimeError: no points" in text
    s = Store(url)
    n_coll_kinect = int(((s.column("cls") == 0) & (s.column("camera") == 0)).sum())
    line = next(x for x in text.splitlines() if x.startswith("collision"))
    assert int(line.split()[1].replace(",", "")) == n_coll_kinect
    assert out_png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert main(["info", url, "--json"]) == 0
    stats = json.loads(capsys.readouterr().out)
    assert stats["graphs"] == s.num_graphs
    assert np.isclose(sum(stats["score_histogram"]["realsense"]), int((s.column("camera") == 1).sum()))


def test_info_recomputes_outdated_stats_and_breaks_lock(tmp_path, capsys):
    url = str(tmp_path / "s")
    fill_store(url)  # never finalized: no stats.json
    w = StoreWriter(url)
    w.acquire_lock(heartbeat=False)
    assert main(["info", url]) == 0
    assert "stats computed now" in capsys.readouterr().out
    assert main(["info", url, "--break-lock"]) == 2  # its holder (this process) is alive: refused
    assert "refusing to break the lock of a live writer" in capsys.readouterr().err and read_lock(w.fs) is not None
    assert main(["info", url, "--break-lock", "--force"]) == 0
    assert "removed the lock of run" in capsys.readouterr().out
    assert read_lock(w.fs) is None


def test_info_not_a_store(tmp_path, capsys):
    assert main(["info", str(tmp_path / "nothing")]) == 2
    assert "is not a gtg-data store" in capsys.readouterr().err
