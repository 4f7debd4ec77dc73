"""`gtg-data repair STORE`: rebuild a damaged store's bookkeeping from what is intact; mark the rest for `run`."""

from __future__ import annotations

from gtg_data.cli._help import DefaultsHelpFormatter


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "repair", help="bring a damaged store back: rebuild records, manifest, index, columns; mark damaged units",
        description="Under the writer lock: remove temporary files of killed writers (zarr *.partial), fix "
                    "gtg_meta.json's graph settings from the data, restore commit records missing from manifest/ "
                    "out of manifest.parquet, verify every committed unit (rebuild an index part from intact "
                    "arrays; record any other damaged unit as failed, so the next `gtg-data run` rebuilds exactly "
                    "those), then rebuild manifest.parquet, stats.json, the column segments and the metadata's "
                    "counts and checksums from the records. Prints what it did; exit status 1 when units were "
                    "marked for rebuilding.",
        formatter_class=DefaultsHelpFormatter,
    )
    p.add_argument("store", help="store path or fsspec URL")
    p.add_argument("--deep", action="store_true", help="verify units with their sha256 content hashes too (slower)")
    p.add_argument("--workers", type=int, default=0, help="parallel dask threads of the verify step (0 = CPU cores)")
    p.set_defaults(func=run)


def run(args) -> int:
    from gtg_data.store.tools.repair import repair_store

    report = repair_store(args.store, deep=args.deep, workers=args.workers)
    for line in report.lines():
        print(line)
    if report.marked:
        print(f"{len(report.marked)} unit(s) marked failed: the next `gtg-data run` of the recipe rebuilds them")
        return 1
    print("store repaired; nothing to rebuild")
    return 0
