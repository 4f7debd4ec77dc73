"""Commit records: manifest/<key>.json per unit (the source of truth) and their compacted copy manifest.parquet.

A unit exists for readers only once its record is written. Opening a store does not list manifest/: it
reads manifest.parquet (every record as of the last finalize) and overlays the few units the journal
(changes/) names as touched since, reading just their records. `read_manifest` (the full listing) is
only for `finalize(full=True)` and `gtg-data migrate`.
"""

from __future__ import annotations

import io
import json

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from gtg_data.errors import SchemaError
from gtg_data.store.fs import StoreFS
from gtg_data.store.journal import list_changes
from gtg_data.store.layout import COMPACT_MANIFEST, MANIFEST_DIR, UnitSpec
from gtg_data.store.meta import validate_manifest_entry


def manifest_path(key: str) -> str:
    return f"{MANIFEST_DIR}/{key}.json"


def read_entry(fs: StoreFS, key: str) -> dict | None:
    """The commit record of one unit, validated; None when it has none."""
    source = f"{fs.url}/{manifest_path(key)}"
    try:
        data = fs.read_bytes(manifest_path(key))
    except FileNotFoundError:
        return None
    try:
        entry = json.loads(data)
    except json.JSONDecodeError as exc:
        raise SchemaError(source, f"not valid JSON: {exc}") from exc
    validate_manifest_entry(entry, source)
    if entry["key"] != key:
        raise SchemaError(source, f"entry key {entry['key']!r} does not match its file name")
    return entry


def list_record_keys(fs: StoreFS) -> list[str]:
    """The keys of every per-unit record file under manifest/ (one listing), in canonical unit order."""
    keys = [name[: -len(".json")] for name in fs.listdir(MANIFEST_DIR)
            if name.endswith(".json") and ".tmp-" not in name]  # skip temporary files of interrupted writes
    return sorted(keys, key=UnitSpec.parse)


def read_manifest(fs: StoreFS) -> dict[str, dict]:
    """Every per-unit record (committed and failed) by listing manifest/, in canonical unit order."""
    entries = {}
    for key in list_record_keys(fs):
        entry = read_entry(fs, key)
        if entry is not None:
            entries[entry["key"]] = entry
    return entries


# ---------------------------------------------------------------- manifest.parquet
_LIST = pa.list_(pa.int64())
CATALOG_SCHEMA = pa.schema([
    ("key", pa.string()), ("scene", pa.int16()), ("camera", pa.string()), ("frame", pa.int16()),
    ("status", pa.string()), ("num_graphs", pa.int64()), ("num_nodes", pa.int64()),
    ("candidate_hash", pa.string()), ("label_hash", pa.string()), ("stored_bytes", pa.int64()),
    ("row_start", pa.int64()), ("collision", pa.int64()), ("low_quality", pa.int64()), ("feasible", pa.int64()),
    ("source_counts", _LIST), ("score_histogram", _LIST), ("nodes_histogram", _LIST),
    ("nodes_min", pa.int64()), ("nodes_max", pa.int64()), ("inside_total", pa.int64()),
    ("extra_columns", pa.string()), ("record", pa.string()),
])
# what opening a store reads of manifest.parquet (the histograms and full records stay on disk)
OPEN_COLUMNS = ("key", "scene", "camera", "frame", "status", "num_graphs", "num_nodes", "label_hash",
                "extra_columns", "stored_bytes")


def entries_table(entries) -> pa.Table:
    """manifest.parquet rows of commit records (row_start left 0: `merge` numbers them)."""
    entries = list(entries)
    cols: dict[str, list] = {f.name: [] for f in CATALOG_SCHEMA}
    for e in entries:
        ps = e.get("partial_stats") or {}
        cc = e["class_counts"]
        for name in ("key", "scene", "camera", "frame", "status", "num_graphs", "num_nodes", "candidate_hash",
                     "label_hash"):
            cols[name].append(e[name])
        cols["stored_bytes"].append(int(e.get("stored_bytes") or 0))
        cols["row_start"].append(0)
        for name in ("collision", "low_quality", "feasible"):
            cols[name].append(int(cc[name]))
        for name in ("source_counts", "score_histogram", "nodes_histogram"):
            cols[name].append(ps.get(name, []))
        for name in ("nodes_min", "nodes_max", "inside_total"):
            cols[name].append(int(ps.get(name, 0)))
        cols["extra_columns"].append(json.dumps(e.get("extra_columns") or {}, sort_keys=True))
        cols["record"].append(json.dumps(e, sort_keys=True, default=str))
    return pa.table({f.name: pa.array(cols[f.name], f.type) for f in CATALOG_SCHEMA}, schema=CATALOG_SCHEMA)


def read_catalog(fs: StoreFS, columns=None) -> pa.Table:
    """manifest.parquet (only `columns` when given); an empty table when the store has none yet."""
    names = list(columns) if columns is not None else CATALOG_SCHEMA.names
    try:
        data = fs.read_bytes(COMPACT_MANIFEST)
    except FileNotFoundError:
        return CATALOG_SCHEMA.empty_table().select(names)
    try:
        return pq.read_table(io.BytesIO(data), columns=names)
    except (pa.ArrowInvalid, KeyError) as exc:
        raise SchemaError(f"{fs.url}/{COMPACT_MANIFEST}", f"not a manifest table: {exc}") from exc


def write_catalog(fs: StoreFS, table: pa.Table) -> None:
    buf = pa.BufferOutputStream()
    pq.write_table(table, buf, compression="zstd")
    fs.write_bytes(COMPACT_MANIFEST, buf.getvalue().to_pybytes())


def merge(old: pa.Table, new: pa.Table, drop_keys) -> pa.Table:
    """`old` without the rows of drop_keys, plus the rows `new` (see `entries_table`), in canonical order with
    row_start renumbered."""
    drop = sorted(set(drop_keys) | set(new.column("key").to_pylist()))
    kept = old.filter(pc.invert(pc.is_in(old.column("key"), pa.array(drop, pa.string())))) if drop else old
    new = new.select(old.column_names)
    table = pa.concat_tables([kept, new]) if len(new) else kept
    if len(table):
        table = table.sort_by([("scene", "ascending"), ("camera", "ascending"), ("frame", "ascending")])
    if "row_start" in table.column_names:
        committed = pc.equal(table.column("status"), "committed").to_numpy(zero_copy_only=False)
        n = np.where(committed, table.column("num_graphs").to_numpy(), 0).astype(np.int64)
        starts = np.cumsum(n) - n
        table = table.set_column(table.schema.get_field_index("row_start"), "row_start",
                                 pa.array(np.where(committed, starts, -1), pa.int64()))
    return table


def current_catalog(fs: StoreFS, columns=None) -> tuple[pa.Table, dict[str, list[str]], dict[str, dict | None]]:
    """The store's commit records now: manifest.parquet overlaid with the units the journal names.

    Returns (table in canonical order, {key: journal markers}, {touched key: its record or None}).
    One object read plus one listing when nothing changed since the last finalize.
    """
    names = list(columns) if columns is not None else list(CATALOG_SCHEMA.names)
    for needed in ("key", "scene", "camera", "frame", "status", "num_graphs"):
        if needed not in names:
            names.append(needed)
    table = read_catalog(fs, names)
    changes = list_changes(fs)
    touched = {key: read_entry(fs, key) for key in changes}
    if changes:
        table = merge(table, entries_table(e for e in touched.values() if e is not None), changes)
    return table, changes, touched
