"""finalize: fold the units touched since the last finalize into the store-wide files, in O(touched units) requests
and the memory of a few chunks.

Steps (schemas/store.md, "Finalize"): list changes/ -> read the touched units' commit records in batches
(repairing a missing index part or partial stats from the arrays) -> one streamed pass that merges them
with the old manifest.parquet row group by row group into the new one, sums stats.json and rebuilds the
column segments of the touched partitions -> gtg_meta.json counts -> delete the journal markers folded in.
A crash at any step leaves the markers, so the next finalize redoes the work; every step is idempotent.
"""

from __future__ import annotations

import json
import logging
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np
import pyarrow as pa

from gtg_data.progress import progress
from gtg_data.store.format.changes import clear_changes, list_changes
from gtg_data.store.format.integrity import file_checksum
from gtg_data.store.format.layout import (
    COMPACT_MANIFEST,
    FORMAT_VERSION,
    STATS_FILE,
    UnitSpec,
    index_part_path,
    manifest_path,
)
from gtg_data.store.format.manifest import (
    CatalogWriter,
    entries_table,
    iter_catalog,
    list_record_keys,
    merge_sorted,
    partition_code,
    partition_codes,
    read_entry,
)
from gtg_data.store.format.meta import now_iso

log = logging.getLogger(__name__)
READ_THREADS = 16  # concurrent record reads / part checks of a finalize
FOLD_BATCH = 1000  # commit records held in memory at once while folding the journal


def _part_ok(fs, entry: dict, check: bool) -> bool:
    """The unit's index part exists (and, with check, matches the record's `index_part` checksum)."""
    from gtg_data.errors import StoreError
    from gtg_data.store.format.partials import read_index_part

    if not check or not entry.get("index_part"):
        return fs.exists(index_part_path(entry["key"]))
    try:
        read_index_part(fs, entry["key"], columns=["row"], expected=entry["index_part"])
        return True
    except (FileNotFoundError, StoreError):
        return False


def _complete(fs, entry: dict, max_nodes: int, check: bool = False) -> dict:
    """A committed record with its index part present (with check: intact) and partial stats filled (repaired
    from the arrays); the record's `index_part` checksum follows a rebuilt part."""
    from gtg_data.store.engine.rebuild import unit_part_and_stats
    from gtg_data.store.format.partials import table_bytes, write_index_part

    if entry["partial_stats"] is not None and _part_ok(fs, entry, check):
        return entry
    part, ps, nbytes = unit_part_and_stats(fs, entry, max_nodes)
    log.warning("unit %s of %s: rebuilt its %s from the arrays", entry["key"], fs.url,
                "index part" if entry["partial_stats"] is not None else "partial stats and index part")
    checksum = write_index_part(fs, entry["key"], table_bytes(part))
    new = dict(entry)
    if entry["partial_stats"] is None:
        new.update(partial_stats=ps, stored_bytes=nbytes, format_version=FORMAT_VERSION)
    new["index_part"] = checksum
    if new != entry:
        fs.write_json(manifest_path(entry["key"]), new)
    return new


@dataclass
class _Fold:
    """Folding the journal: yields the touched units' manifest rows batch by batch, in canonical order, and
    records which journalled keys had no record (in flight, or died before their commit)."""

    fs: object
    keys: list
    changes: dict
    max_nodes: int
    show_progress: bool
    check_parts: bool = False
    pending: list = field(default_factory=list)

    def __iter__(self):
        batch = FOLD_BATCH
        bar = progress(total=len(self.keys), desc="finalize", unit="unit", disable=None if self.show_progress else True)
        with ThreadPoolExecutor(max_workers=READ_THREADS) as pool:  # small reads: latency-bound on object stores
            for start in range(0, len(self.keys), batch):
                chunk = self.keys[start:start + batch]
                records = list(pool.map(lambda k: read_entry(self.fs, k), chunk))
                self.pending += [k for k, e in zip(chunk, records) if e is None and k in self.changes]
                entries = list(pool.map(lambda e: _complete(self.fs, e, self.max_nodes, self.check_parts)
                                        if e["status"] == "committed" else e, [e for e in records if e is not None]))
                bar.update(len(chunk))
                if entries:
                    yield entries_table(entries)
        bar.close()


class _Segments:
    """Rebuilds the column segments of the touched partitions while the merged manifest streams past.

    The stream is in canonical order, so each partition's units arrive together: one partition's unit list
    is held at a time, and its segment is rewritten as soon as the stream moves on.
    """

    def __init__(self, fs, partitions: set, touched_keys, old_files: dict):
        """touched_keys None: every segment is rebuilt from the index parts (a full finalize); old_files: the
        recorded [size, crc32c] of the old segments (gtg_meta.json `files`); `files` collects the new ones."""
        self.fs, self.partitions, self.touched, self.old_files = fs, partitions, touched_keys, old_files
        self._codes = np.array(sorted(partition_code(*p) for p in partitions), np.int64)
        self.current, self.units, self.done, self.unit_reads = None, [], set(), 0
        self.parts: dict[str, list | None] = {}  # key -> its record's index_part checksum
        self.files: dict[str, list | None] = {}  # segment path -> new [size, crc32c] (None: deleted)

    def add(self, chunk: pa.Table) -> None:
        """Take the rows of touched partitions (selected in Arrow; the rest of the store is never a Python
        object), flushing each partition's segment when its rows end."""
        rows = np.flatnonzero(np.isin(partition_codes(chunk), self._codes))
        if not len(rows):
            return
        import json

        cols = ("key", "status", "scene", "camera", "num_graphs", "label_hash", "record")
        for k, st, sc, cam, n, lh, rec in zip(*(chunk.column(c).take(pa.array(rows)).to_pylist() for c in cols)):
            if (sc, cam) != self.current:
                self._flush()
                self.current = (sc, cam)
            if st == "committed":
                self.units.append((k, int(n), lh))
                self.parts[k] = json.loads(rec).get("index_part")

    def _flush(self) -> None:
        if self.current is not None and self.current in self.partitions:
            self._update(*self.current, self.units)
        self.current, self.units, self.parts = None, [], {}

    def close(self) -> None:
        self._flush()
        for sc, cam in sorted(self.partitions - self.done):  # partitions left without any unit
            self._update(sc, cam, [])

    def _update(self, scene, camera, units) -> None:
        from gtg_data.store.format.columns import update_segment
        from gtg_data.store.format.layout import segment_path
        from gtg_data.store.format.partials import read_index_part

        def read_unit(key):  # the part is checked against its record: a damaged part never reaches a segment
            t = read_index_part(self.fs, key, columns=["cls", "score"], expected=self.parts.get(key))
            return {"cls": t.column("cls").to_numpy(), "score": t.column("score").to_numpy()}

        path = segment_path(scene, camera)
        reads, checksum = update_segment(self.fs, scene, camera, units=units, touched=self.touched, read_unit=read_unit,
                                         expected=self.old_files.get(path))
        self.unit_reads += reads
        self.files[path] = checksum
        self.done.add((scene, camera))


def _partition(key: str) -> tuple[int, str]:
    spec = UnitSpec.parse(key)
    return int(spec.scene), spec.camera


def finalize_store(writer, *, show_progress: bool = True, full: bool = False) -> dict:
    """See StoreWriter.finalize. Returns stats.json's content; `writer.last_finalize` says what it did.

    One pass: the old manifest.parquet (without the touched rows) and the touched units' new rows, both in
    canonical order, are merged chunk by chunk into the new manifest.parquet; stats.json is summed and the
    touched partitions' segments are rebuilt from the same stream. Memory: one fold batch of records, one
    row group of the old table and one partition's unit list, whatever the size of the store.
    """
    from gtg_data.store.engine.index import StatsSum
    from gtg_data.store.format.columns import list_segment_partitions

    fs, max_nodes = writer.fs, writer.meta.graph["max_nodes"]
    changes = list_changes(fs)
    keys = sorted(set(changes) | set(list_record_keys(fs)) if full else set(changes), key=UnitSpec.parse)
    partitions = {_partition(k) for k in keys}
    if full:  # rebuilt from the records alone (manifest.parquet is not read: it may be the damaged part);
        partitions |= list_segment_partitions(fs)  # segments of partitions without a record go
        old = iter(())
    else:
        old = iter_catalog(fs, drop=keys)
    fold = _Fold(fs, keys, changes, max_nodes, show_progress, check_parts=full)
    stats = StatsSum(max_nodes)
    files = {} if full else dict(writer.meta.files)  # gtg_meta.json `files`: checksums of the store-wide files
    segments = _Segments(fs, partitions, None if full else set(keys), files)
    with CatalogWriter(fs) as out:
        for chunk in merge_sorted(old, fold):
            chunk = out.write(chunk)
            stats.add(chunk)
            segments.add(chunk)
    segments.close()
    files[COMPACT_MANIFEST] = out.checksum
    for path, checksum in segments.files.items():
        if checksum is None:
            files.pop(path, None)
        else:
            files[path] = checksum
    stats = stats.result()
    stats_bytes = json.dumps(stats, indent=2, sort_keys=True).encode()
    fs.write_bytes(STATS_FILE, stats_bytes)
    files[STATS_FILE] = file_checksum(stats_bytes)
    writer.meta.files = dict(sorted(files.items()))

    writer.meta.counts = {"units_committed": stats["units"]["committed"], "units_failed": stats["units"]["failed"],
                          "graphs": int(stats["graphs"]), "nodes": int(stats["nodes_per_graph"]["total"])}
    writer.meta.class_counts = {k: int(v) for k, v in stats["class_counts"]["all"].items()}
    writer.meta.finalized = now_iso()
    writer._write_meta()
    pending = set(fold.pending)
    done = [name for key, names in changes.items() if key not in pending for name in names]
    clear_changes(fs, done)
    writer.last_finalize = {"touched_units": len(keys), "pending_units": len(pending),
                            "partitions": len(partitions), "segment_unit_reads": segments.unit_reads,
                            "full": bool(full)}
    return stats
