"""finalize: fold the units touched since the last finalize into the store-wide files, in O(touched units).

Steps (schemas/store.md, "Finalize"): list changes/ -> read the touched units' commit records (repairing a
missing index part or partial stats from the arrays) -> merge them into manifest.parquet -> stats.json
summed from the partial stats -> rebuild the column segments of the touched partitions -> gtg_meta.json
counts -> delete the journal markers folded in. A crash at any step leaves the markers, so the next
finalize redoes the work; every step is idempotent.
"""

from __future__ import annotations

import logging
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import pyarrow as pa

from gtg_data.progress import progress
from gtg_data.store.journal import clear_changes, list_changes
from gtg_data.store.layout import FORMAT_VERSION, STATS_FILE, UnitSpec, index_part_path
from gtg_data.store.manifest import (
    CATALOG_SCHEMA,
    entries_table,
    list_record_keys,
    merge,
    read_catalog,
    read_entry,
    write_catalog,
)
from gtg_data.store.meta import now_iso

log = logging.getLogger(__name__)
READ_THREADS = 16  # concurrent record reads / part checks of a finalize
FOLD_BATCH = 1000  # commit records held in memory at once while folding the journal


def _complete(fs, entry: dict, max_nodes: int, part_known: bool = False) -> dict:
    """A committed record with its index part present and partial stats filled (repaired from the arrays)."""
    from gtg_data.store.partials import write_index_part
    from gtg_data.store.repair import unit_part_and_stats

    has_part = part_known or fs.exists(index_part_path(entry["key"]))
    if entry["partial_stats"] is not None and has_part:
        return entry
    part, ps, nbytes = unit_part_and_stats(fs, entry, max_nodes)
    log.warning("unit %s of %s: rebuilt its %s from the arrays", entry["key"], fs.url,
                "index part" if entry["partial_stats"] is not None else "partial stats and index part")
    write_index_part(fs, entry["key"], part)
    if entry["partial_stats"] is None:
        entry = {**entry, "partial_stats": ps, "stored_bytes": nbytes, "format_version": FORMAT_VERSION}
        fs.write_json(f"manifest/{entry['key']}.json", entry)
    return entry


@dataclass
class _Folded:
    """What folding the journal produced: the new manifest rows and what the later steps need to know."""

    rows: pa.Table
    pending: list = field(default_factory=list)  # journalled keys with no record (in flight, or died)
    partitions: set = field(default_factory=set)  # (scene, camera) of the records read
    record_keys: set = field(default_factory=set)


def _fold_records(fs, keys: list, changes: dict, max_nodes: int, show_progress: bool,
                  batch: int | None = None) -> _Folded:
    """Read and complete the records of `keys`, `batch` at a time, into manifest rows.

    Only one batch of records is held as Python objects (about 50 KB each); what accumulates is their
    Arrow rows (about 5.5 KB a unit). manifest.parquet itself is still merged whole (docs/scale.md).
    """
    batch = batch or FOLD_BATCH
    out, tables = _Folded(rows=CATALOG_SCHEMA.empty_table()), []
    bar = progress(total=len(keys), desc="finalize", unit="unit", disable=None if show_progress else True)
    with ThreadPoolExecutor(max_workers=READ_THREADS) as pool:  # small reads: latency-bound on object stores
        for start in range(0, len(keys), batch):
            chunk = keys[start:start + batch]
            records = list(pool.map(lambda k: read_entry(fs, k), chunk))
            out.pending += [k for k, e in zip(chunk, records) if e is None and k in changes]
            entries = list(pool.map(lambda e: _complete(fs, e, max_nodes) if e["status"] == "committed" else e,
                                    [e for e in records if e is not None]))
            out.partitions |= {(e["scene"], e["camera"]) for e in entries}
            out.record_keys |= {e["key"] for e in entries}
            tables.append(entries_table(entries))
            bar.update(len(chunk))
    bar.close()
    if tables:
        out.rows = pa.concat_tables(tables)
    return out


def finalize_store(writer, show_progress: bool = True, full: bool = False) -> dict:
    """See StoreWriter.finalize. Returns stats.json's content; `writer.last_finalize` says what it did."""
    from gtg_data.store.index import stats_from_catalog
    from gtg_data.store.partials import read_index_part
    from gtg_data.store.segments import update_segment

    fs, max_nodes = writer.fs, writer.meta.graph["max_nodes"]
    changes = list_changes(fs)
    old = read_catalog(fs)
    keys = sorted(set(changes) | set(list_record_keys(fs)) if full else set(changes), key=UnitSpec.parse)
    folded = _fold_records(fs, keys, changes, max_nodes, show_progress)
    drop = set(keys) | (set(old.column("key").to_pylist()) if full else set())
    pending = folded.pending
    table = merge(old, folded.rows, drop)
    folded.rows = old = None  # the merged table is what stays
    write_catalog(fs, table)
    stats = stats_from_catalog(table, max_nodes)
    fs.write_json(STATS_FILE, stats)

    # column segments of the touched partitions
    parts_touched = set(folded.partitions)
    parts_touched |= {(int(k[1:5]), k.split("_")[1]) for k in drop if k not in folded.record_keys}
    if full:
        parts_touched |= {(int(s), c) for s, c in zip(table.column("scene").to_pylist(),
                                                       table.column("camera").to_pylist())}
    by_part: dict[tuple, list] = {}
    columns = ("key", "status", "scene", "camera", "num_graphs", "label_hash")
    for k, st, sc, cam, n, lh in zip(*(table.column(c).to_pylist() for c in columns)):
        if st == "committed" and (sc, cam) in parts_touched:
            by_part.setdefault((sc, cam), []).append((k, int(n), lh))

    def read_unit(key):
        t = read_index_part(fs, key, ["cls", "score"])
        return {"cls": t.column("cls").to_numpy(), "score": t.column("score").to_numpy()}

    unit_reads = 0
    touched_keys = set(keys) if not full else set(table.column("key").to_pylist())
    for sc, cam in sorted(parts_touched):
        unit_reads += update_segment(fs, sc, cam, by_part.get((sc, cam), []), touched_keys, read_unit)

    writer.meta.counts = {"units_committed": stats["units"]["committed"], "units_failed": stats["units"]["failed"],
                          "graphs": int(stats["graphs"]), "nodes": int(stats["nodes_per_graph"]["total"])}
    writer.meta.class_counts = {k: int(v) for k, v in stats["class_counts"]["all"].items()}
    writer.meta.finalized = now_iso()
    writer._write_meta()
    done = [name for key, names in changes.items() if key not in pending for name in names]
    clear_changes(fs, done)
    writer.last_finalize = {"touched_units": len(keys), "pending_units": len(pending),
                            "partitions": len(parts_touched), "segment_unit_reads": unit_reads, "full": bool(full)}
    return stats
