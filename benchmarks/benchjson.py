"""--json PATH for the benchmarks: one JSON object per run with fixed keys (docs/benchmarks.md).

{"bench": name, "format": "gtg-data/bench", "version": 1, "time": UTC ISO, "cpus": n, "load_avg_1m": x,
 "figures": {key: number | bool | str | null}}; the figure keys of each benchmark are listed in
docs/benchmarks.md and stay fixed (a figure not measured in a run is null).
"""

from __future__ import annotations

import json
import math
import os
from datetime import datetime, timezone
from pathlib import Path

FORMAT = "gtg-data/bench"
VERSION = 1


def add_json_arg(ap) -> None:
    ap.add_argument("--json", type=Path, metavar="PATH", help="also write the figures as JSON to PATH")


def _clean(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if hasattr(v, "item"):  # numpy scalars
        return _clean(v.item())
    return v


def write_json(path, bench: str, figures: dict, keys: tuple[str, ...]) -> None:
    """Write `figures` (exactly the fixed `keys`; missing ones as null) for benchmark `bench` to `path`."""
    extra = sorted(set(figures) - set(keys))
    if extra:
        raise KeyError(f"{bench}: figures {extra} are not among its fixed keys (docs/benchmarks.md)")
    if path is None:
        return
    doc = {"bench": bench, "format": FORMAT, "version": VERSION,
           "time": datetime.now(timezone.utc).isoformat(timespec="seconds"), "cpus": os.cpu_count(),
           "load_avg_1m": round(os.getloadavg()[0], 2), "figures": {k: _clean(figures.get(k)) for k in keys}}
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(doc, indent=2) + "\n")
