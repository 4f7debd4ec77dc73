"""`gtg-data repair`: bring a damaged store back from what is intact, and mark the rest for the next run.

Under the writer lock, in this order (each step works from files the previous ones made sound):
1. stale temporary files of killed writers go (zarr's `<name>.<uuid>.partial`, the store's `.tmp-<hex>`);
2. gtg_meta.json: a document that parses but fails its checksum or disagrees with the data gets its graph
   settings from the data (graph.k from the units' nbr arrays, graph.max_nodes from the commit records'
   nodes histograms) and its counts and `files` from the full finalize of step 5;
3. commit records: a unit listed in manifest.parquet whose `manifest/<key>.json` is gone gets its record back
   from the table's lossless `record` column; a unit folder without any record is marked failed;
4. every committed unit is verified (`gtg_data.store.tools.verify`): a unit whose only damage is its index part
   keeps its data and gets the part rebuilt from its arrays; any other damaged unit is recorded as failed, so
   the next `gtg-data run` rebuilds exactly those;
5. `finalize(full=True)`: manifest.parquet, stats.json, every column segment and the counts and checksums
   of gtg_meta.json are rebuilt from the records and the index parts (the damaged ones are not read).
"""

from __future__ import annotations

import json
import logging
import os
import re
from dataclasses import dataclass, field

from gtg_data.errors import GtgDataError, StoreError
from gtg_data.store.format.fs import StoreFS
from gtg_data.store.format.layout import (
    COMPACT_MANIFEST,
    META_FILE,
    UNITS_GROUP,
    index_part_path,
    manifest_path,
)

log = logging.getLogger(__name__)
_STALE = re.compile(r"(\.[0-9a-f]{32}\.partial|\.tmp-[0-9a-f]{32})$")  # zarr's and StoreFS's temporary files
REPAIR_PREFIX = "damaged (gtg-data repair): "  # error text of a unit repair marked for rebuilding


@dataclass(kw_only=True)
class RepairReport:  # filled in step by step
    url: str
    removed_partials: list[str] = field(default_factory=list)
    meta_fixed: list[str] = field(default_factory=list)  # what was wrong with gtg_meta.json
    records_restored: list[str] = field(default_factory=list)
    parts_rebuilt: list[str] = field(default_factory=list)
    marked: dict[str, str] = field(default_factory=dict)  # unit -> why it is to be rebuilt
    catalog_rebuilt: bool = False

    def lines(self) -> list[str]:
        out = [f"removed      {p}" for p in self.removed_partials]
        out += [f"metadata     {m}" for m in self.meta_fixed]
        out += [f"restored     {manifest_path(k)} (from manifest.parquet)" for k in self.records_restored]
        out += [f"rebuilt      {index_part_path(k)} (from the unit's arrays)" for k in self.parts_rebuilt]
        out += [f"marked       {k}: {why}" for k, why in self.marked.items()]
        out.append("rebuilt      manifest.parquet, stats.json, columns/ and the gtg_meta.json counts and checksums")
        return out


def remove_stale_partials(fs: StoreFS) -> list[str]:
    """Delete the temporary files killed writers left (local stores; object stores write whole objects)."""
    if not fs.local:
        return []
    removed = []
    for dirpath, _dirs, files in os.walk(fs.root):
        for name in files:
            if _STALE.search(name):
                path = os.path.join(dirpath, name)
                os.remove(path)
                removed.append(os.path.relpath(path, fs.root).replace(os.sep, "/"))
    return sorted(removed)


def _raw_meta(fs: StoreFS) -> dict:
    try:
        data = json.loads(fs.read_bytes(META_FILE))
    except FileNotFoundError:
        raise StoreError(f"{fs.url} has no {META_FILE}: not a gtg-data store, nothing to repair") from None
    except ValueError as exc:
        raise StoreError(f"{fs.url}/{META_FILE} is not valid JSON ({exc}): its recipe and settings cannot be rebuilt "
                         "from the data; restore it from a copy") from None
    if not isinstance(data, dict):
        raise StoreError(f"{fs.url}/{META_FILE} is not a JSON object: restore it from a copy")
    return data


def _fix_meta(writer, report: RepairReport) -> None:
    """Graph settings of gtg_meta.json from the data (counts and `files` follow in the full finalize)."""
    from gtg_data.store.engine.reader import Store
    from gtg_data.store.format.meta import checksum_problem
    from gtg_data.store.tools.verify import _units_k

    problem = checksum_problem(_raw_meta(writer.fs))
    if problem:
        report.meta_fixed.append(f"{META_FILE}: {problem.split(' (run', 1)[0]}")
    store = Store(writer.url, verify=False)
    k = _units_k(store)
    if k is not None and k != writer.meta.graph["k"]:
        report.meta_fixed.append(f"graph.k {writer.meta.graph['k']} -> {k} (the units' nbr arrays)")
        writer.meta.graph["k"] = k
    lengths = set()
    for u in store.units[:8]:
        rec = store.record(u.key) or {}
        hist = (rec.get("partial_stats") or {}).get("nodes_histogram")
        if hist:
            lengths.add(len(hist) - 1)
    if len(lengths) == 1 and (m := lengths.pop()) != writer.meta.graph["max_nodes"]:
        report.meta_fixed.append(f"graph.max_nodes {writer.meta.graph['max_nodes']} -> {m} (the commit records)")
        writer.meta.graph["max_nodes"] = m


def _restore_records(writer, report: RepairReport) -> None:
    """Records listed in manifest.parquet but gone from manifest/ come back from its `record` column; unit
    folders with no record anywhere are marked failed (their commit cannot be proven)."""
    from gtg_data.store.format.changes import mark_changed
    from gtg_data.store.format.manifest import list_record_keys, read_catalog

    fs = writer.fs
    present = set(list_record_keys(fs))
    try:
        table = read_catalog(fs, columns=["key", "record"])
        report.catalog_rebuilt = False
    except GtgDataError as exc:  # damaged: rebuilt by the full finalize; its records cannot help
        log.warning("%s", exc)
        report.catalog_rebuilt = True
        table = None
    listed = {}
    if table is not None:
        listed = dict(zip(table.column("key").to_pylist(), table.column("record").to_pylist()))
    for key, text in listed.items():
        if key in present:
            continue
        mark_changed(fs, key)
        fs.write_bytes(manifest_path(key), json.dumps(json.loads(text), indent=2, sort_keys=True).encode())
        report.records_restored.append(key)
    folders = set(fs.listdir(UNITS_GROUP)) - {"zarr.json"}
    for key in sorted(folders - present - set(listed)):
        try:
            writer.write_failure(key, REPAIR_PREFIX + "unit data without a commit record", keep_data=False)
            report.marked[key] = "unit data without a commit record"
        except ValueError:  # not a unit key: left alone
            continue


def repair_store(url, *, deep: bool = False, workers: int = 0, show_progress: bool | None = None) -> RepairReport:
    """Repair the store at url (module docstring); returns what was done. StoreError where nothing can be."""
    from gtg_data.store.engine.writer import StoreWriter
    from gtg_data.store.tools.verify import verify_store

    url = str(url)
    fs = StoreFS(url)
    _raw_meta(fs)  # refuse early when the metadata itself cannot be read
    report = RepairReport(url=url)
    writer = StoreWriter(url, check_meta=False)
    with writer:
        report.removed_partials = remove_stale_partials(fs)
        _restore_records(writer, report)
        if report.catalog_rebuilt:  # units must be listable before they can be verified
            writer.finalize(show_progress=False, full=True)
        _fix_meta(writer, report)
        writer._write_meta()  # graph settings fixed (and the checksum current) before the units are verified
        result = verify_store(url, workers=workers, deep=deep, show_progress=show_progress)
        for v in result.damaged:
            if all(p.derived for p in v.problems):  # only the index part: rebuilt from the intact arrays
                fs.delete(index_part_path(v.key))
                report.parts_rebuilt.append(v.key)
                continue
            why = "; ".join(p.line() for p in v.problems[:3])
            writer.write_failure(v.key, REPAIR_PREFIX + why, traceback=None, keep_data=False)
            report.marked[v.key] = why
        writer.finalize(show_progress=False, full=True)
    return report


__all__ = ["RepairReport", "repair_store", "remove_stale_partials", "COMPACT_MANIFEST"]
