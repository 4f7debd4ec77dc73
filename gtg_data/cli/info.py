"""`gtg-data info STORE`: summary of a dataset store; optional score histogram PNG; lock breaking."""

from __future__ import annotations

import json

from gtg_data.cli._help import DefaultsHelpFormatter


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "info", help="summarise a dataset store (units, classes per camera, size; score histogram)",
        description="Print a summary of a gtg-data store: format, source, units committed/failed, graphs per "
                    "class and camera, nodes per graph, size on disk and the writer lock. Uses stats.json when it "
                    "is current, otherwise sums the units' partial statistics (no unit data is read). --histogram writes the score histogram per camera "
                    "with log counts (paper fig:data_hist).",
        formatter_class=DefaultsHelpFormatter,
    )
    p.add_argument("store", help="store path or fsspec URL")
    p.add_argument("--histogram", metavar="OUT.png", help="write the score histogram per camera (log y) as PNG")
    p.add_argument("--json", action="store_true", help="print the statistics as JSON instead of text")
    p.add_argument("--failed", type=int, default=10, metavar="N", help="list at most N failed units with their error")
    p.add_argument("--du", action="store_true",
                   help="measure the size on disk by listing every file (slow on object stores); default: the "
                        "unit data sizes recorded at commit")
    p.add_argument("--break-lock", action="store_true",
                   help="remove lock.json of a dead writer; refused while its holder may be alive (this host: its "
                        "process exists; another host: a heartbeat fresher than the stale limit) unless --force")
    p.add_argument("--force", action="store_true",
                   help="with --break-lock: remove the lock even of a holder that looks alive (its run then stops "
                        "before its next commit)")
    p.set_defaults(func=run)


def run(args) -> int:
    from gtg_data.store import Store, break_lock
    from gtg_data.store.tools.summary import current_stats, format_summary

    store = Store(args.store)
    if args.break_lock:
        held = break_lock(store.fs, force=args.force)
        print(f"removed the lock of {held.describe()}" if held else "no lock to remove")
    stats, from_file = current_stats(store)
    if args.json:
        print(json.dumps(stats, indent=2))
    else:
        print(format_summary(store, stats, from_file, name=args.store, failed=args.failed, du=args.du))
    if args.histogram:  # after the summary, so a bad --histogram path never costs the user the summary
        _write_histogram(stats, args.histogram, args.store, quiet=args.json)
    return 0


def _write_histogram(stats: dict, path: str, name: str, quiet: bool) -> None:
    """The score histogram PNG at `path`, its folder created; GtgDataError naming the path when it cannot be."""
    from pathlib import Path

    from gtg_data.errors import GtgDataError
    from gtg_data.plots.histogram import plot_score_histogram

    out = Path(path)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        plot_score_histogram(stats, out, title=f"Score distribution per camera: {name}")
    except OSError as exc:
        raise GtgDataError(f"--histogram {path}: cannot write the PNG ({exc.strerror or exc}); "
                           "the summary above is complete") from exc
    if not quiet:
        print(f"histogram    {path}")
