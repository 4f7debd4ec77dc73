"""One table of every benchmark figure written by `make bench` (out/bench/*.json, benchjson format).

Usage: python benchmarks/summary.py [out/bench]
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from benchjson import FORMAT


def _fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:,.3g}" if abs(v) < 100 else f"{v:,.0f}"
    return str(v)


def summary(folder: Path) -> str:
    rows = []
    for path in sorted(Path(folder).glob("*.json")):
        doc = json.loads(path.read_text())
        if doc.get("format") != FORMAT:
            continue
        for key, v in doc["figures"].items():
            rows.append((doc["bench"], key, _fmt(v), f"{doc['load_avg_1m']:.1f}"))
    if not rows:
        return f"no benchmark JSON in {folder}"
    w = [max(len(r[i]) for r in rows + [("bench", "figure", "value", "load")]) for i in range(4)]
    line = lambda r: "  ".join(c.ljust(w[i]) if i < 2 else c.rjust(w[i]) for i, c in enumerate(r))  # noqa: E731
    return "\n".join([line(("bench", "figure", "value", "load")), "  ".join("-" * x for x in w), *map(line, rows)])


if __name__ == "__main__":
    print(summary(Path(sys.argv[1] if len(sys.argv) > 1 else "out/bench")))
