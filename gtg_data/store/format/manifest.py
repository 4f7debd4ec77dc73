"""Commit records: manifest/<key>.json per unit (the source of truth) and their compacted copy manifest.parquet.

A unit exists for readers only once its record is written. Opening a store does not list manifest/: it
reads manifest.parquet (every record as of the last finalize) and overlays the few units the journal
(changes/) names as touched since, reading just their records. `read_manifest` (the full listing) is
only for `finalize(full=True)` and `gtg-data migrate`.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Iterator

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from gtg_data.cameras import CAMERAS
from gtg_data.errors import SchemaError
from gtg_data.store.format.changes import list_changes
from gtg_data.store.format.fs import StoreFS
from gtg_data.store.format.layout import COMPACT_MANIFEST, MANIFEST_DIR, UnitSpec, manifest_path
from gtg_data.store.format.meta import validate_manifest_entry
from gtg_data.store.format.parquet_bytes import read_parquet_bytes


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


def read_catalog(fs: StoreFS, *, columns=None, on_bytes=None) -> pa.Table:
    """manifest.parquet (only `columns` when given); an empty table when the store has none yet.
    on_bytes(data) sees the file's bytes first (a reader checks them against gtg_meta.json)."""
    names = list(columns) if columns is not None else CATALOG_SCHEMA.names
    try:
        data = fs.read_bytes(COMPACT_MANIFEST)
    except FileNotFoundError:
        return CATALOG_SCHEMA.empty_table().select(names)
    if on_bytes is not None:
        on_bytes(data)
    try:
        return read_parquet_bytes(data, columns=names)
    except (OSError, pa.ArrowException, KeyError) as exc:
        raise SchemaError(f"{fs.url}/{COMPACT_MANIFEST}", f"not a manifest table: {exc}") from exc


# ------------------------------------------------------------ streaming: finalize in the memory of a few chunks
CATALOG_BATCH = 1000  # manifest.parquet rows per row group, and per chunk when it is read back in a stream
_FRAMES = 1 << 14  # frame < 10000 (UnitSpec)
_CAMERA_ORDER = sorted(CAMERAS)


def canonical_order(table: pa.Table) -> np.ndarray:
    """int64 sort key of manifest rows equal to the canonical unit order (scene, camera, frame)."""
    cam = pc.index_in(table.column("camera"), pa.array(_CAMERA_ORDER)).to_numpy(zero_copy_only=False)
    return ((table.column("scene").to_numpy().astype(np.int64) * len(_CAMERA_ORDER) + cam.astype(np.int64))
            * _FRAMES + table.column("frame").to_numpy().astype(np.int64))


def partition_codes(table: pa.Table) -> np.ndarray:
    """int64 code of each row's (scene, camera) partition, in canonical order (see partition_code)."""
    return canonical_order(table) // _FRAMES


def partition_code(scene: int, camera: str) -> int:
    return int(scene) * len(_CAMERA_ORDER) + _CAMERA_ORDER.index(camera)


def iter_catalog(fs: StoreFS, *, columns=None, drop=()) -> Iterator[pa.Table]:
    """manifest.parquet as a stream of chunks in canonical order (rows of `drop` keys left out).

    Holds one row group at a time: finalize and the stale-stats path of `info` never load the whole table.
    """
    names = list(columns) if columns is not None else CATALOG_SCHEMA.names
    drop = pa.array(sorted(drop), pa.string()) if drop else None
    try:  # a local file through Arrow's own reader: no Python-backed buffers (parquet_bytes.py)
        fh = pa.OSFile(fs.path(COMPACT_MANIFEST)) if fs.local else fs.open(COMPACT_MANIFEST, "rb")
    except FileNotFoundError:
        return
    with fh:
        try:
            batches = pq.ParquetFile(fh, page_checksum_verification=True).iter_batches(batch_size=CATALOG_BATCH,
                                                                                        columns=names)
            for batch in batches:
                chunk = pa.Table.from_batches([batch])
                if drop is not None:
                    chunk = chunk.filter(pc.invert(pc.is_in(chunk.column("key"), drop)))
                if len(chunk):
                    yield chunk
        except (OSError, pa.ArrowException, KeyError) as exc:
            raise SchemaError(f"{fs.url}/{COMPACT_MANIFEST}", f"not a manifest table: {exc}") from exc


def merge_sorted(*streams: Iterable[pa.Table]) -> Iterator[pa.Table]:
    """Merge streams of manifest chunks, each in canonical order and with disjoint keys, into one such stream.

    Each step emits every buffered row up to the smallest "last key seen" of the streams still running:
    no later chunk can sort before it. At most one chunk per stream is buffered.
    """
    its = [iter(s) for s in streams]
    bufs: list[pa.Table | None] = [None] * len(its)
    done = [False] * len(its)
    while True:
        for i, it in enumerate(its):
            while not done[i] and (bufs[i] is None or not len(bufs[i])):
                try:
                    bufs[i] = next(it)
                except StopIteration:
                    done[i] = True
        live = [i for i, b in enumerate(bufs) if b is not None and len(b)]
        if not live:
            return
        orders = {i: canonical_order(bufs[i]) for i in live}
        running = [orders[i][-1] for i in live if not done[i]]
        bound = min(running) if running else np.iinfo(np.int64).max
        out = []
        for i in live:
            n = int(np.searchsorted(orders[i], bound, side="right"))
            if n:
                out.append((orders[i][:n], bufs[i].slice(0, n)))
                bufs[i] = bufs[i].slice(n)
        if len(out) == 1:
            yield out[0][1]
        else:
            names = out[0][1].column_names
            chunk = pa.concat_tables([t.select(names) for _, t in out])
            yield chunk.take(pa.array(np.argsort(np.concatenate([o for o, _ in out]), kind="stable")))


class _ChecksummedFile:
    """A binary file that keeps the size and crc32c of everything written through it (no second read)."""

    def __init__(self, fh):
        import google_crc32c

        self._fh, self.size, self.crc = fh, 0, google_crc32c.Checksum()

    def write(self, data) -> int:
        data = bytes(data)
        self.crc.update(data)
        self.size += len(data)
        return self._fh.write(data)

    def hexdigest(self) -> str:
        return self.crc.hexdigest().decode()

    def tell(self) -> int:
        return self.size

    def flush(self) -> None:
        self._fh.flush()

    def close(self) -> None:  # the stream closes the file itself
        pass

    @property
    def closed(self) -> bool:
        return False

    def writable(self) -> bool:
        return True


class CatalogWriter:
    """Writes manifest.parquet chunk by chunk, numbering row_start with a running offset, in row groups of
    CATALOG_BATCH rows; the file replaces the old one only when the writer closes without an error."""

    def __init__(self, fs: StoreFS, *, row_group: int | None = None):
        self.fs, self.row_group = fs, row_group or CATALOG_BATCH
        self.next_row = 0  # global id of the next committed unit's first graph
        self._pending: list[pa.Table] = []
        self._pending_rows = 0

    def __enter__(self) -> CatalogWriter:
        self._stream = self.fs.write_stream(COMPACT_MANIFEST)
        self._out = _ChecksummedFile(self._stream.__enter__())
        self._writer = pq.ParquetWriter(self._out, CATALOG_SCHEMA, compression="zstd", write_page_checksum=True)
        return self

    @property
    def checksum(self) -> list:
        """[size, crc32c] of the file written (complete once the writer has closed): gtg_meta.json `files`."""
        return [self._out.size, self._out.hexdigest()]

    def write(self, chunk: pa.Table) -> pa.Table:
        """Append rows (in canonical order, after those already written); returns them with row_start set."""
        chunk = chunk.select(CATALOG_SCHEMA.names)
        if len(chunk):
            committed = pc.equal(chunk.column("status"), "committed").to_numpy(zero_copy_only=False)
            n = np.where(committed, chunk.column("num_graphs").to_numpy(), 0).astype(np.int64)
            starts = self.next_row + np.cumsum(n) - n
            self.next_row += int(n.sum())
            chunk = chunk.set_column(chunk.schema.get_field_index("row_start"), "row_start",
                                     pa.array(np.where(committed, starts, -1), pa.int64()))
        self._pending.append(chunk)
        self._pending_rows += len(chunk)
        if self._pending_rows >= self.row_group:
            self._flush()
        return chunk

    def _flush(self) -> None:
        if self._pending_rows:
            self._writer.write_table(pa.concat_tables(self._pending).cast(CATALOG_SCHEMA), row_group_size=self.row_group)
        self._pending, self._pending_rows = [], 0

    def __exit__(self, exc_type, exc, tb):
        try:
            if exc_type is None:
                self._flush()
            self._writer.close()
        except BaseException as err:
            self._stream.__exit__(type(err), err, err.__traceback__)
            raise
        return self._stream.__exit__(exc_type, exc, tb)


def merge(old: pa.Table, new: pa.Table, drop_keys) -> pa.Table:
    """`old` without the rows of drop_keys, plus the rows `new` (see `entries_table`), in canonical order with
    row_start renumbered. In memory: for the small overlay of an open (finalize streams, see merge_sorted)."""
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


def current_catalog(fs: StoreFS, *, columns=None, on_bytes=None
                    ) -> tuple[pa.Table, dict[str, list[str]], dict[str, dict | None]]:
    """The store's commit records now: manifest.parquet overlaid with the units the journal names.

    Returns (table in canonical order, {key: journal markers}, {touched key: its record or None}).
    One object read plus one listing when nothing changed since the last finalize.
    """
    names = list(columns) if columns is not None else list(CATALOG_SCHEMA.names)
    for needed in ("key", "scene", "camera", "frame", "status", "num_graphs"):
        if needed not in names:
            names.append(needed)
    table = read_catalog(fs, columns=names, on_bytes=on_bytes)
    changes = list_changes(fs)
    touched = {key: read_entry(fs, key) for key in changes}
    if changes:
        table = merge(table, entries_table(e for e in touched.values() if e is not None), changes)
    return table, changes, touched
