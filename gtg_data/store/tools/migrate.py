"""`gtg-data migrate`: convert a format 1.x store to format 2 in place (resumable, under the store lock).

1.x keeps one commit record per unit and one index.parquet that every finalize rebuilt from all units;
2.0 adds per-unit index parts, partial stats in the records, manifest.parquet, the journal and the column
segments (schemas/store.md). Unit arrays are unchanged, so migration writes, per committed unit, its index
part and its record with partial stats (computed from the label, source and graph-size arrays, once), then
switches the format version and runs a finalize. A unit whose record already says 2.x and whose part
exists is skipped, so an interrupted migration resumes where it stopped; 1.x readers keep working until
the version switch.
"""

from __future__ import annotations

import logging
from concurrent.futures import ThreadPoolExecutor

import zarr

from gtg_data.errors import StoreError
from gtg_data.progress import progress
from gtg_data.store.format.changes import mark_changed
from gtg_data.store.format.fs import StoreFS
from gtg_data.store.format.layout import (
    FORMAT_NAME,
    FORMAT_VERSION,
    META_FILE,
    V1_INDEX_FILE,
    index_part_path,
    manifest_path,
)
from gtg_data.store.format.lock import StoreLock
from gtg_data.store.format.manifest import read_manifest
from gtg_data.store.format.meta import StoreMeta, now_iso, parse_version

log = logging.getLogger(__name__)
MIGRATES_FROM = (1,)  # MAJOR versions this code converts


def _migrate_unit(fs: StoreFS, entry: dict, max_nodes: int) -> bool:
    """Write one unit's index part and 2.0 record; False when it was migrated already."""
    from gtg_data.store.engine.rebuild import unit_part_and_stats
    from gtg_data.store.format.partials import write_index_part

    key = entry["key"]
    done = entry["format_version"].split(".")[0] == FORMAT_VERSION.split(".")[0]
    if done and (entry["status"] != "committed" or fs.exists(index_part_path(key))):
        return False
    mark_changed(fs, key)
    entry = dict(entry, format_version=FORMAT_VERSION)
    if entry["status"] == "committed":
        part, ps, nbytes = unit_part_and_stats(fs, entry, max_nodes)
        write_index_part(fs, key, part)
        entry.update(partial_stats=ps, stored_bytes=nbytes)
    fs.write_json(manifest_path(key), entry)  # last: marks the unit as migrated
    return True


def migrate_store(url, *, threads: int = 4, show_progress: bool = True) -> dict:
    """Convert the store at url to this code's format; returns {from, to, units, migrated}."""
    fs = StoreFS(url)
    if not fs.exists(META_FILE):
        raise StoreError(f"{url} is not a gtg-data store: it has no {META_FILE}")
    source = f"{fs.url}/{META_FILE}"
    meta = StoreMeta.from_json(fs.read_bytes(META_FILE), source, accept_majors=MIGRATES_FROM)
    old_version = meta.format_version
    if parse_version(old_version, source)[0] == parse_version(FORMAT_VERSION, "gtg_data")[0]:
        return {"from": old_version, "to": old_version, "units": None, "migrated": 0}
    lock = StoreLock(fs)
    lock.acquire(heartbeat=True)
    try:
        entries = read_manifest(fs)  # the one full listing of the store's life
        max_nodes = int(meta.graph["max_nodes"])
        bar = progress(total=len(entries), desc="migrate", unit="unit", disable=None if show_progress else True)
        migrated = 0
        with ThreadPoolExecutor(max_workers=max(1, int(threads))) as pool:
            for did in pool.map(lambda e: _migrate_unit(fs, e, max_nodes), entries.values()):
                migrated += bool(did)
                bar.update(1)
        bar.close()
        fs.delete(V1_INDEX_FILE)  # superseded by index/ (and its gid column by manifest.parquet row_start)
        meta.format_version = FORMAT_VERSION
        meta.updated = now_iso()
        fs.write_bytes(META_FILE, meta.to_json().encode())
        root = zarr.open_group(store=fs.zarr_store, mode="a")
        root.attrs.update({"gtg_format": FORMAT_NAME, "format_version": FORMAT_VERSION})
        from gtg_data.store.engine.writer import StoreWriter

        StoreWriter(url).finalize(show_progress=show_progress)
    finally:
        lock.release()
    log.info("migrated %s from format %s to %s (%d units converted)", url, old_version, FORMAT_VERSION, migrated)
    return {"from": old_version, "to": FORMAT_VERSION, "units": len(entries), "migrated": migrated}
