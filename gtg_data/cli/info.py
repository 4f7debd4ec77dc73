"""`gtg-data info STORE`: summary of a dataset store; optional score histogram PNG; lock breaking."""

from __future__ import annotations

import argparse
import json

from gtg_data.cameras import CAMERAS
from gtg_data.label_classes import CLASS_NAMES
from gtg_data.store import Store, break_lock, read_lock
from gtg_data.store.index import build_index, build_stats, plot_score_histogram
from gtg_data.store.lock import STALE_AFTER_S, is_stale


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "info", help="summarise a dataset store (units, classes per camera, size; score histogram)",
        description="Print a summary of a gtg-data store: format, source, units committed/failed, graphs per "
                    "class and camera, nodes per graph, size on disk and the writer lock. Uses stats.json when it "
                    "is current, otherwise reads the columns. --histogram writes the score histogram per camera "
                    "with log counts (paper fig:data_hist).",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("store", help="store path or fsspec URL")
    p.add_argument("--histogram", metavar="OUT.png", help="write the score histogram per camera (log y) as PNG")
    p.add_argument("--json", action="store_true", help="print the statistics as JSON instead of text")
    p.add_argument("--failed", type=int, default=10, metavar="N", help="list at most N failed units with their error")
    p.add_argument("--break-lock", action="store_true",
                   help="remove lock.json (only when its writer is known to be dead, e.g. on another host)")
    p.set_defaults(func=run)


def _current_stats(store: Store) -> tuple[dict, bool]:
    """stats.json if it matches the committed units, else statistics computed now (second value: from file)."""
    try:
        stats = store.stats()
        if stats["graphs"] == store.num_graphs and stats["units"]["committed"] == len(store.units):
            return stats, True
    except Exception:  # absent or outdated stats.json: recompute
        pass
    return build_stats(store, build_index(store)), False


def run(args) -> int:
    store = Store(args.store)
    if args.break_lock:
        held = break_lock(store.fs)
        print(f"removed the lock of {held.describe()}" if held else "no lock to remove")
    stats, from_file = _current_stats(store)
    if args.histogram:
        plot_score_histogram(stats, args.histogram, title=f"Score distribution per camera: {args.store}")
    if args.json:
        print(json.dumps(stats, indent=2))
        return 0
    m = store.meta
    manifest = store.manifest()
    failed = [e for e in manifest.values() if e["status"] == "failed"]
    size = store.size_bytes()
    print(f"store        {args.store}")
    print(f"format       {m.format_version} (written by gtg-data {m.code_version}); created {m.created}, "
          f"updated {m.updated}")
    print(f"source       {m.source['root'] or '?'} ({m.source['kind']}); config hash {m.config_hash}")
    print(f"units        {len(store.units)} committed, {len(failed)} failed")
    print(f"graphs       {store.num_graphs:,}; size on disk {size / 2**20:,.1f} MiB"
          + ("" if from_file else "  (stats computed now: run finalize to refresh stats.json)"))
    header = f"{'class':<13}" + "".join(f"{c:>12}" for c in (*CAMERAS, "all"))
    print(header)
    for name in CLASS_NAMES.values():
        row = [stats["class_counts"][c][name] for c in (*CAMERAS, "all")]
        print(f"{name:<13}" + "".join(f"{v:>12,}" for v in row))
    npg = stats["nodes_per_graph"]
    print(f"nodes/graph  mean {npg['mean']:.1f} (inside {npg['mean_inside']:.1f}, outside {npg['mean_outside']:.1f}), "
          f"min {npg['min']}, max {npg['max']}, empty graphs {npg['empty_graphs']}")
    lock = read_lock(store.fs)
    if lock is None:
        print("lock         none")
    else:
        stale, why = is_stale(lock, STALE_AFTER_S)
        print(f"lock         {lock.describe()}" + (f"  STALE: {why}" if stale else ""))
    for e in failed[: args.failed]:
        print(f"failed       {e['key']}: {e['error']}")
    if len(failed) > args.failed:
        print(f"failed       ... and {len(failed) - args.failed} more")
    if args.histogram:
        print(f"histogram    {args.histogram}")
    return 0
