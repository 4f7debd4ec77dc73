"""`gtg-data verify STORE`: recompute every unit's checksums and invariants against the manifest."""

from __future__ import annotations

from gtg_data.cli._help import DefaultsHelpFormatter
from gtg_data.cli._workers import add_fanout_flags, scheduler_of


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "verify", help="check a store's files, checksums and invariants against its manifest",
        description="Check every committed unit of a gtg-data store (or --units): each file listed in its manifest "
                    "entry exists with its size and crc32c, the arrays decode with the recorded row counts (and "
                    "give the recorded sha256 content hashes: always for units without file checksums (migrated from 1.x), with --deep for all), "
                    "the CSR invariants hold (node_ptr, n_inside, node_region, neighbour indices) and the class counts match; then each unit's index part and stats.json against the commit records. "
                    "Prints a verdict per unit; exit status 1 when anything is damaged, each finding naming "
                    "unit, array and file. --mark-damaged records the damaged units as failed, so the next "
                    "`gtg-data run` rebuilds exactly those.",
        formatter_class=DefaultsHelpFormatter,
    )
    p.add_argument("store", help="store path or fsspec URL")
    p.add_argument("--units", help="only these unit keys, comma separated (e.g. s0000_kinect_f0000,s0001_kinect_f0000); the "
                        "store-level checks then cover their index parts and stats.json")
    add_fanout_flags(p, policy="raise", workers_help="threads of this process checking units (0 = CPU cores)",
                     scheduler_help="where the units are checked: 'threads' (threads of this process), 'inline' (one "
                                    "after another), or the address of a dask scheduler, e.g. tcp://HOST:8786, whose "
                                    "workers read the store (default: threads)")
    p.add_argument("--mark-damaged", action="store_true",
                   help="record damaged units as failed in the manifest (takes the writer lock)")
    p.add_argument("--deep", action="store_true",
                   help="also recompute the sha256 content hashes of units that have file checksums (slower)")
    p.add_argument("--quiet", action="store_true", help="print only damaged units and the summary")
    p.set_defaults(func=run)


def run(args) -> int:
    from gtg_data.store.tools.verify import mark_damaged, verify_store

    units = [u.strip() for u in args.units.split(",") if u.strip()] if args.units else None
    report = verify_store(args.store, units=units, workers=args.workers, scheduler=scheduler_of(args),
                          deep=args.deep)
    for v in report.verdicts:
        if v.ok:
            if not args.quiet:
                note = "  (no file checksums (migrated 1.x unit): content hashes only)" if v.legacy else ""
                print(f"ok       {v.key}  {v.files_checked} files, {v.bytes_checked / 1e6:.2f} MB{note}")
        else:
            print(f"DAMAGED  {v.key}")
            for p in v.problems:
                print(f"  {p.line()}")
    for p in report.store_problems:
        print(f"DAMAGED  {p.line()}")
    print(f"verified {len(report.verdicts)} unit(s), {report.bytes_checked / 1e6:.1f} MB in {report.seconds:.1f} s "
          f"({report.mb_per_s:.1f} MB/s): {len(report.damaged)} damaged unit(s), "
          f"{len(report.store_problems)} store-level problem(s)")
    if args.mark_damaged and report.damaged:
        keys = mark_damaged(args.store, report)
        print(f"marked {len(keys)} unit(s) damaged (failed in the manifest): the next `gtg-data run` rebuilds them")
    return 0 if report.ok else 1
