"""benchmarks/ablation.py: aggregation over seeds (mean, sample std) and the ordering check against the paper."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest


@pytest.fixture(scope="module")
def bench():
    path = Path(__file__).resolve().parents[1] / "benchmarks" / "ablation.py"
    spec = importlib.util.spec_from_file_location("ablation_bench", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _result(aps):
    names = [("inside_only", "Inside Points Only"), ("inside_outside", "Inside & Outside Points"),
             ("ensemble", "Ensemble of 3 Models")]
    return {"rows": [{"variant": v, "configuration": c, "ap": a, "ap_0.8": a / 2, "ap_0.4": a / 3}
                     for (v, c), a in zip(names, aps)]}


def test_aggregate_and_table(bench):
    rows = bench.aggregate([_result([10, 20, 30]), _result([12, 18, 34]), _result([14, 22, 32])])
    assert [r["variant"] for r in rows] == ["inside_only", "inside_outside", "ensemble"]
    assert rows[0]["ap"] == pytest.approx(12.0) and rows[0]["ap_std"] == pytest.approx(2.0)
    assert rows[2]["ap_0.8"] == pytest.approx(16.0) and rows[2]["per_seed_ap"] == [30.0, 34.0, 32.0]
    text = bench.table(rows, "synthetic")
    assert "| Inside Points Only | 12.00 ± 2.00 |" in text and "45.29" in text
    assert "the same as the paper's" in text
    swapped = bench.aggregate([_result([30, 20, 10])])
    assert swapped[0]["ap_std"] == 0.0 and "NOT the same" in bench.table(swapped, "")
    assert set(bench.SIZES) == {"smoke", "cpu", "full"} and bench.SIZES["full"]["ensemble"] == 5
