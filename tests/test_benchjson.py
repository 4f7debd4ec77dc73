"""benchmarks/benchjson.py: fixed keys, nulls for unmeasured figures, unknown keys refused (no timings here)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))


def test_write_json_fixed_keys(tmp_path):
    from benchjson import FORMAT, write_json
    from summary import summary

    keys = ("a_graphs_s", "b_ok", "c_missing")
    write_json(tmp_path / "x.json", "demo", {"a_graphs_s": 12.5, "b_ok": True, "c_missing": float("nan")}, keys)
    doc = json.loads((tmp_path / "x.json").read_text())
    assert doc["bench"] == "demo" and doc["format"] == FORMAT and doc["version"] == 1
    assert list(doc["figures"]) == list(keys)
    assert doc["figures"] == {"a_graphs_s": 12.5, "b_ok": True, "c_missing": None}
    with pytest.raises(KeyError, match="not among its fixed keys"):
        write_json(tmp_path / "y.json", "demo", {"other": 1}, keys)
    table = summary(tmp_path)
    assert "a_graphs_s" in table and "12.5" in table and "yes" in table


def test_every_benchmark_takes_json():
    for p in sorted((Path(__file__).resolve().parents[1] / "benchmarks").glob("bench_*.py")):
        src = p.read_text()
        assert "add_json_arg(" in src and "write_json(" in src and ".json," in src, p.name
