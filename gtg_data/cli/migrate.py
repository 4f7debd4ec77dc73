"""`gtg-data migrate STORE`: convert a store written by an older gtg-data (format 1.x) to the current format."""

from __future__ import annotations

from gtg_data.cli._help import DefaultsHelpFormatter


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "migrate", help="convert a store of an older format (1.x) to the current one, in place",
        description="Convert a gtg-data store written in format 1.x to the current format (schemas/store.md): "
                    "writes each unit's index part and partial statistics once, then manifest.parquet, "
                    "stats.json and the loader's column segments. Unit arrays are not rewritten. Takes the "
                    "store lock; an interrupted migration resumes where it stopped. A current store is left "
                    "as it is.",
        formatter_class=DefaultsHelpFormatter,
    )
    p.add_argument("store", help="store path or fsspec URL")
    p.add_argument("--threads", type=int, default=4, help="units converted concurrently (I/O bound)")
    p.set_defaults(func=run)


def run(args) -> int:
    from gtg_data.store.tools.migrate import migrate_store

    r = migrate_store(args.store, threads=args.threads)
    if r["units"] is None:
        print(f"{args.store}: already format {r['to']}; nothing to do")
    else:
        print(f"{args.store}: format {r['from']} -> {r['to']}; {r['units']} units, {r['migrated']} converted")
    return 0
