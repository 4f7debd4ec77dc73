"""Store: read a gtg-data store (committed units only, canonical order, global graph ids)."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass

import numpy as np
import pyarrow as pa
import zarr

from gtg_data.cameras import CAMERAS
from gtg_data.errors import StoreError
from gtg_data.graphs.csr import CSRGraphs
from gtg_data.store.fs import StoreFS
from gtg_data.store.layout import (
    CANDIDATE_COLUMNS,
    LABEL_COLUMNS,
    META_FILE,
    STATS_FILE,
    UNITS_GROUP,
    UnitSpec,
)
from gtg_data.store.manifest import OPEN_COLUMNS, current_catalog
from gtg_data.store.meta import StoreMeta
from gtg_data.store.segments import SEGMENT_COLUMNS, read_segment

GRAPH_COLUMNS = ("num_nodes", "n_inside")


@dataclass(frozen=True)
class UnitInfo(UnitSpec):
    """A committed unit: its key type (scene, camera, frame; `.key`) plus its place in the global graph order."""

    num_graphs: int
    row_start: int  # global id of its first graph
    num_nodes: int = 0
    label_hash: str | None = None


_DTYPES = frozenset({"bool", "int8", "int16", "int32", "int64", "uint8", "uint16", "uint32", "uint64",
                     "float32", "float64"})  # zarr v3 data types the direct reader handles
_NO_CHUNK = 2**64 - 1  # sharding index entry of a chunk that was never written (reads as the fill value)


class _ShardSliceReader:
    """Row-range reads of one local, sharded zarr v3 array straight from its shard files.

    zarr's generic codec pipeline costs ~4x the Blosc decode itself on the store's small inner chunks
    (asyncio + a thread hop + buffer wrappers per chunk); the loader's round-cache build is bound by it.
    This reader handles exactly the layout the store writes (schemas/store.md: one sharding_indexed codec,
    inner bytes(little)+blosc, index bytes(little)+crc32c at the end, chunked along axis 0 only, default
    "/" chunk keys) and returns the same values zarr would, checking the index checksum as zarr does.
    `for_path` returns None for anything else, and the caller falls back to zarr.
    """

    def __init__(self, root: str, rows: int, shard_rows: int, chunk_rows: int, tail: tuple, dtype, fill):
        self.root, self.rows = root, rows
        self.shard_rows, self.chunk_rows, self.tail = shard_rows, chunk_rows, tail
        self.dtype, self.fill = dtype, fill
        self.n_inner = shard_rows // chunk_rows
        self.suffix = "/0" * len(tail)  # chunk-grid coordinates of the trailing (unchunked) axes
        import google_crc32c
        from numcodecs import Blosc

        self._blosc, self._crc = Blosc(), google_crc32c.value  # Blosc frames carry their own typesize/shuffle

    @classmethod
    def for_path(cls, root: str, path: str):
        """The reader of array `path` under local store `root` from its zarr.json, or None (use zarr)."""
        try:
            with open(os.path.join(root, path, "zarr.json"), "rb") as fh:
                d = json.loads(fh.read())
        except (OSError, ValueError):
            return None
        return cls.from_metadata(d, root, path)

    @classmethod
    def from_metadata(cls, d: dict, root: str, path: str):
        try:
            if d.get("zarr_format") != 3 or d["chunk_grid"]["name"] != "regular" or len(d["codecs"]) != 1:
                return None
            cke = d["chunk_key_encoding"]
            if cke["name"] != "default" or cke.get("configuration", {}).get("separator", "/") != "/":
                return None
            sh = d["codecs"][0]
            conf = sh.get("configuration", {})
            if sh["name"] != "sharding_indexed" or conf.get("index_location", "end") != "end":
                return None
            inner = [c["name"] for c in conf["codecs"]]
            index = [c["name"] for c in conf["index_codecs"]]
            endian_ok = all(c.get("configuration", {}).get("endian", "little") == "little"
                            for c in (*conf["codecs"], *conf["index_codecs"]) if c["name"] == "bytes")
            if inner != ["bytes", "blosc"] or index != ["bytes", "crc32c"] or not endian_ok:
                return None
            shape, shard, chunk = d["shape"], d["chunk_grid"]["configuration"]["chunk_shape"], conf["chunk_shape"]
            tail = tuple(shape[1:])
            if len(shape) < 1 or tuple(shard[1:]) != tail or tuple(chunk[1:]) != tail or shard[0] % chunk[0]:
                return None
            if d.get("node_type") != "array" or d.get("storage_transformers") or d["data_type"] not in _DTYPES:
                return None
            dtype = np.dtype(d["data_type"]).newbyteorder("<")
            fill = d.get("fill_value")
            if isinstance(fill, str):  # "NaN", "Infinity", "-Infinity" (zarr v3 JSON for special floats)
                fill = {"NaN": np.nan, "Infinity": np.inf, "-Infinity": -np.inf}[fill]
            fill = np.asarray(0 if fill is None else fill).astype(dtype)
        except (AttributeError, KeyError, TypeError, ValueError, OverflowError):
            return None
        return cls(os.path.join(root, path), int(shape[0]), int(shard[0]), int(chunk[0]), tail, dtype, fill)

    def read(self, a: int | None, b: int | None) -> np.ndarray:
        """Rows a:b as a new array (Python/zarr slice semantics: negative and out-of-range bounds clip)."""
        a, b, _ = slice(a, b).indices(self.rows)
        b = max(a, b)
        out = np.empty((b - a, *self.tail), self.dtype)
        row = a
        while row < b:
            s = row // self.shard_rows
            s0 = s * self.shard_rows
            hi = min(b, s0 + self.shard_rows)
            self._read_shard(s, row - s0, hi - s0, out[row - a:hi - a])
            row = hi
        return out

    def _read_shard(self, s: int, lo: int, hi: int, out: np.ndarray) -> None:
        path = f"{self.root}/c/{s}{self.suffix}"
        try:
            fd = os.open(path, os.O_RDONLY)
        except FileNotFoundError:  # shard never written: all fill value, as zarr reads it
            out[...] = self.fill
            return
        try:
            size = os.fstat(fd).st_size
            ilen = 16 * self.n_inner + 4
            raw = os.pread(fd, ilen, size - ilen)
            if len(raw) != ilen or self._crc(raw[:-4]).to_bytes(4, "little") != raw[-4:]:
                raise StoreError(f"{path}: shard index checksum mismatch (store damaged?)")
            index = np.frombuffer(raw, "<u8", count=2 * self.n_inner).reshape(-1, 2)
            c0, c1 = lo // self.chunk_rows, -(-hi // self.chunk_rows)
            ent = index[c0:c1]
            present = ent[:, 0] != _NO_CHUNK
            if present.any():  # one read spanning every needed chunk (the writer stores them in order)
                f0 = int(ent[present, 0].min())
                f1 = int((ent[present, 0] + ent[present, 1]).max())
                buf = os.pread(fd, f1 - f0, f0)
                if len(buf) != f1 - f0:
                    raise StoreError(f"{path}: shard file is truncated (store damaged?)")
                view = memoryview(buf)
        finally:
            os.close(fd)
        cr = self.chunk_rows
        for j, c in enumerate(range(c0, c1)):
            r0, r1 = max(lo, c * cr), min(hi, (c + 1) * cr)
            dst = out[r0 - lo:r1 - lo]
            if not present[j]:
                dst[...] = self.fill
                continue
            off, n = int(ent[j, 0]) - f0, int(ent[j, 1])
            if r1 - r0 == cr:  # whole chunk: decode straight into the output
                self._blosc.decode(view[off:off + n], out=dst)
            else:
                chunk = np.frombuffer(self._blosc.decode(view[off:off + n]), self.dtype).reshape(cr, *self.tail)
                dst[...] = chunk[r0 - c * cr:r1 - c * cr]


class Store:
    """Read access to a store at url (local path or fsspec URL). StoreError if it is no store."""

    def __init__(self, url):
        self.url = str(url)
        self.fs = StoreFS(url)
        if not self.fs.exists(META_FILE):
            what = "does not exist" if not self.fs.exists() else f"has no {META_FILE}"
            raise StoreError(f"{self.url} is not a gtg-data store: it {what}")
        self.meta = StoreMeta.from_json(self.fs.read_bytes(META_FILE), f"{self.url}/{META_FILE}")
        self._arrays: dict[str, zarr.Array] = {}
        self._direct: dict[str, _ShardSliceReader | None] = {}
        self._ptr: dict[str, np.ndarray] = {}
        self.refresh()

    def refresh(self) -> None:
        """Re-read the commit records (units committed since opening become visible).

        Reads manifest.parquet (one object: every record as of the last finalize) and the records of the
        units the journal names as touched since; never lists manifest/.
        """
        table, changes, _ = current_catalog(self.fs, OPEN_COLUMNS)
        self._touched = set(changes)
        status = table.column("status").to_numpy(zero_copy_only=False)
        committed = table.filter(pa.array(status == "committed"))
        self._num_failed = int((status == "failed").sum())
        self._failed_keys = [k for k, st in zip(table.column("key").to_pylist(), status) if st == "failed"]
        keys = committed.column("key").to_pylist()
        n = committed.column("num_graphs").to_numpy().astype(np.int64)
        starts = np.concatenate([[0], np.cumsum(n)]).astype(np.int64)
        self._units = [UnitInfo(int(sc), cam, int(fr), int(g), int(st), int(nn), lh) for sc, cam, fr, g, st, nn, lh
                       in zip(committed.column("scene").to_pylist(), committed.column("camera").to_pylist(),
                              committed.column("frame").to_pylist(), n.tolist(), starts[:-1].tolist(),
                              committed.column("num_nodes").to_pylist(), committed.column("label_hash").to_pylist())]
        extras = committed.column("extra_columns").to_pylist()
        self._extras = {k: json.loads(x) for k, x in zip(keys, extras) if x != "{}"}
        self._no_extras = len(self._extras) < len(keys)
        self._stored_bytes = int(np.asarray(committed.column("stored_bytes").to_numpy(), np.int64).sum())
        self._by_key = {u.key: u for u in self._units}
        self._starts = starts
        self._records = None
        self._arrays.clear()
        self._direct.clear()
        self._ptr.clear()

    # ---------------------------------------------------------------- catalogue
    @property
    def units(self) -> list[UnitInfo]:
        return list(self._units)

    @property
    def num_graphs(self) -> int:
        return int(self._starts[-1])

    @property
    def chunk_graphs(self) -> int:
        """Rows per storage chunk of the per-candidate arrays: read blocks of this size, in storage order."""
        return int(self.meta.layout["graph_chunk"])

    def manifest(self) -> dict[str, dict]:
        """All commit records, committed and failed, keyed by unit (read on first use: the full records)."""
        if self._records is None:
            from gtg_data.store.writer import records_of

            table, _, _ = current_catalog(self.fs, ["record"])
            self._records = records_of(table)
        return dict(self._records)

    @property
    def failed_units(self) -> list[str]:
        """Keys of the units recorded as failed."""
        return list(self._failed_keys)

    @property
    def stored_bytes(self) -> int:
        """Bytes of the committed units' arrays, as recorded at their commits (no listing)."""
        return self._stored_bytes

    def unit(self, key) -> UnitInfo:
        key = UnitSpec.parse(key).key
        if key not in self._by_key:
            raise StoreError(f"unit {key} is not committed in {self.url}")
        return self._by_key[key]

    # ---------------------------------------------------------------- arrays
    def _array(self, path: str) -> zarr.Array:
        arr = self._arrays.get(path)
        if arr is None:
            try:
                arr = zarr.open_array(store=self.fs.zarr_store, path=path, mode="r")
            except (FileNotFoundError, KeyError, zarr.errors.NodeTypeValidationError) as exc:
                raise StoreError(f"{self.url}: array {path} is missing (store damaged?)") from exc
            self._arrays[path] = arr
        return arr

    def _rows(self, path: str, a: int | None, b: int | None) -> np.ndarray:
        """Rows a:b of the array at path: straight from the shard files where the layout allows, else zarr."""
        if path not in self._direct:
            self._direct[path] = _ShardSliceReader.for_path(self.fs.root, path) if self.fs.local else None
        reader = self._direct[path]
        return reader.read(a, b) if reader is not None else self._array(path)[a:b]

    def _column_path(self, u: UnitInfo, name: str) -> str:
        base = f"{UNITS_GROUP}/{u.key}"
        if name in LABEL_COLUMNS:
            return f"{base}/labels/{u.label_hash}/{name}"
        if name in CANDIDATE_COLUMNS or name == "grasp" or name in self._extras.get(u.key, ()):
            return f"{base}/candidates/{name}"
        if name == "n_inside":
            return f"{base}/graphs/n_inside"
        raise StoreError(f"unknown column {name!r}; known: {self.column_names()}")

    def column_names(self) -> list[str]:
        """Standard columns plus extra provenance columns present in every committed unit."""
        extra = None
        if not self._no_extras:
            for names in self._extras.values():
                extra = set(names) if extra is None else extra & set(names)
        return ["grasp", *CANDIDATE_COLUMNS, *LABEL_COLUMNS, *GRAPH_COLUMNS, *sorted(extra or ())]

    def node_ptr(self, key) -> np.ndarray:
        """(N+1,) node offsets of a unit (cached: small, and needed for every graph read)."""
        u = self.unit(key)
        if u.key not in self._ptr:
            self._ptr[u.key] = self._rows(f"{UNITS_GROUP}/{u.key}/graphs/node_ptr", None, None)
        return self._ptr[u.key]

    def read_columns(self, key, names, start: int = 0, stop: int | None = None) -> dict[str, np.ndarray]:
        """Per-candidate columns of rows start:stop of one unit."""
        u = self.unit(key)
        stop = u.num_graphs if stop is None else stop
        out = {}
        for name in names:
            if name == "num_nodes":
                out[name] = np.diff(self.node_ptr(u.key)[start:stop + 1])
            else:
                out[name] = self._rows(self._column_path(u, name), start, stop)
        return out

    def column(self, name: str) -> np.ndarray:
        """One per-candidate column over all graphs in global order (e.g. "score", "cls", "camera")."""
        if name not in self.column_names():
            raise StoreError(f"unknown column {name!r}; known: {self.column_names()}")
        n = np.array([u.num_graphs for u in self._units], np.int64)
        if name in ("scene", "frame", "camera"):  # constant per unit: no read at all
            per_unit = [CAMERAS.index(u.camera) if name == "camera" else getattr(u, name) for u in self._units]
            return np.repeat(np.asarray(per_unit, CANDIDATE_COLUMNS[name][0]), n)
        if name in SEGMENT_COLUMNS:
            return self._segment_column(name)
        parts = [self.read_columns(u.key, [name])[name] for u in self._units if u.num_graphs]
        if not parts:
            dtype = {**{k: v[0] for k, v in CANDIDATE_COLUMNS.items()}, **LABEL_COLUMNS,
                     "grasp": "float32", "num_nodes": "int64", "n_inside": "int16"}.get(name, "float32")
            return np.zeros((0, 17) if name == "grasp" else 0, dtype)
        return np.concatenate(parts)

    def _segment_column(self, name: str) -> np.ndarray:
        """cls or score of every graph: from the column segments where they match the current units (one read
        per partition, in parallel), else from the units' arrays."""
        from concurrent.futures import ThreadPoolExecutor

        groups: dict[tuple, list[UnitInfo]] = {}
        for u in self._units:
            groups.setdefault((u.scene, u.camera), []).append(u)

        def load(part):
            units = groups[part]
            seg = None if any(u.key in self._touched for u in units) else read_segment(self.fs, *part, columns=(name,))
            if seg is not None and seg[0] == [(u.key, u.num_graphs, u.label_hash) for u in units]:
                return seg[1][name]
            return np.concatenate([self.read_columns(u.key, [name])[name] for u in units]) if units else None

        out = np.empty(self.num_graphs, LABEL_COLUMNS[name])  # filled in place: no second copy at the end
        starts = {part: units[0].row_start for part, units in groups.items()}

        def fill(part):
            values = load(part)
            if values is not None:
                out[starts[part]:starts[part] + len(values)] = values

        with ThreadPoolExecutor(max_workers=8) as pool:
            list(pool.map(fill, list(groups)))
        return out

    def read_graphs(self, key, start: int = 0, stop: int | None = None) -> CSRGraphs:
        """Graphs start:stop of one unit as CSRGraphs (one contiguous read per node array)."""
        u = self.unit(key)
        stop = u.num_graphs if stop is None else stop
        if not 0 <= start <= stop <= u.num_graphs:
            raise ValueError(f"rows {start}:{stop} out of range for unit {u.key} with {u.num_graphs} graphs")
        ptr = self.node_ptr(u.key)[start:stop + 1]
        a, b = int(ptr[0]), int(ptr[-1])
        base = f"{UNITS_GROUP}/{u.key}/graphs"
        return CSRGraphs(
            self._rows(f"{base}/node_xyz", a, b), self._rows(f"{base}/node_region", a, b),
            self._rows(f"{base}/nbr", a, b), ptr - a, self._rows(f"{base}/n_inside", start, stop),
        )

    def locate(self, global_id: int) -> tuple[UnitInfo, int]:
        """(unit, row) of a global graph id."""
        if not 0 <= global_id < self.num_graphs:
            raise ValueError(f"graph id {global_id} out of range 0..{self.num_graphs - 1}")
        i = int(np.searchsorted(self._starts, global_id, side="right") - 1)
        return self._units[i], int(global_id - self._starts[i])

    def _spans(self, global_start: int, global_stop: int):
        if not 0 <= global_start <= global_stop <= self.num_graphs:
            raise ValueError(f"rows {global_start}:{global_stop} out of range 0..{self.num_graphs}")
        first = int(np.searchsorted(self._starts, global_start, side="right") - 1)
        for i in range(max(first, 0), len(self._units)):  # one step per unit touched, not per graph
            u = self._units[i]
            a, b = max(global_start, u.row_start), min(global_stop, u.row_start + u.num_graphs)
            if a >= global_stop:
                break
            if b > a:
                yield u, a - u.row_start, b - u.row_start

    def read_rows(self, global_start: int, global_stop: int) -> CSRGraphs:
        """Graphs with global ids global_start:global_stop, across unit boundaries."""
        parts = [self.read_graphs(u.key, a, b) for u, a, b in self._spans(global_start, global_stop)]
        if len(parts) == 1:  # within one unit (the loader's blocks never cross units): no concatenating copy
            return parts[0]
        return CSRGraphs.concat(parts) if parts else CSRGraphs.empty(self.meta.graph["k"])

    def read_rows_columns(self, global_start: int, global_stop: int, names) -> dict[str, np.ndarray]:
        """Per-candidate columns of global rows global_start:global_stop."""
        parts = [self.read_columns(u.key, names, a, b) for u, a, b in self._spans(global_start, global_stop)]
        return {n: np.concatenate([p[n] for p in parts]) if parts else np.zeros(0) for n in names}

    # ---------------------------------------------------------------- derived files
    def index(self):
        """One row per committed candidate in global order, with gid (schemas/store.md "index"), from the
        units' index parts. O(graphs): for queries use `index_dataset()` or DuckDB/polars on index/."""
        from gtg_data.store.index import global_index

        return global_index(self)

    def index_dataset(self):
        """The index parts under index/ as one hive-partitioned pyarrow dataset (camera, scene partitions)."""
        from gtg_data.store.index import index_dataset

        return index_dataset(self.fs)

    def stats(self) -> dict:
        """stats.json as of the last finalize (StoreError before the first)."""
        if not self.fs.exists(STATS_FILE):
            raise StoreError(f"{self.url} has no {STATS_FILE}: run StoreWriter.finalize() first")
        return self.fs.read_json(STATS_FILE)

    def current_stats(self) -> dict:
        """The statistics of the units committed now, summed from their partial stats (no unit data read)."""
        from gtg_data.store.index import STATS_COLUMNS, stats_from_catalog

        table, _, _ = current_catalog(self.fs, STATS_COLUMNS)
        return stats_from_catalog(table, self.meta.graph["max_nodes"])

    def size_bytes(self) -> int:
        """Bytes under the store root: walks every file (slow on an object store; see stored_bytes)."""
        return self.fs.size_bytes()


def open_store(url) -> Store:
    """Open a store for reading (StoreError if url is no store or of another major format version)."""
    return Store(url)
