"""Store: read a gtg-data store (committed units only, canonical order, global graph ids)."""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np
import pyarrow as pa
import zarr

from gtg_data.cameras import CAMERAS
from gtg_data.errors import StoreError
from gtg_data.graphs.csr import CSRGraphs
from gtg_data.store.engine.shards import ShardSliceReader
from gtg_data.store.format.columns import SEGMENT_COLUMNS, read_segment
from gtg_data.store.format.fs import StoreFS
from gtg_data.store.format.layout import (
    CANDIDATE_COLUMNS,
    COMPACT_MANIFEST,
    LABEL_COLUMNS,
    META_FILE,
    STATS_FILE,
    UnitSpec,
    candidate_array,
    graph_array,
    label_array,
    unit_path,
)
from gtg_data.store.format.manifest import OPEN_COLUMNS, current_catalog
from gtg_data.store.format.meta import StoreMeta

GRAPH_COLUMNS = ("num_nodes", "n_inside")


@dataclass(frozen=True, kw_only=True)
class UnitInfo(UnitSpec):
    """A committed unit: its key type (scene, camera, frame; `.key`) plus its place in the global graph order."""

    num_graphs: int
    row_start: int  # global id of its first graph
    num_nodes: int = 0
    label_hash: str | None = None


class Store:
    """Read access to a store at url (local path or fsspec URL). StoreError if it is no store."""

    def __init__(self, url, *, verify: bool = True):
        """verify: check each array's files against the manifest checksums the first time it is read
        (integrity.py); a listed file that is missing is a StoreError either way."""
        self.url = str(url)
        self.verify = bool(verify)
        self.fs = StoreFS(url)
        if not self.fs.exists(META_FILE):
            what = "does not exist" if not self.fs.exists() else f"has no {META_FILE}"
            raise StoreError(f"{self.url} is not a gtg-data store: it {what}")
        self.meta = StoreMeta.from_json(self.fs.read_bytes(META_FILE), f"{self.url}/{META_FILE}",
                                        check_checksum=self.verify)
        self._arrays: dict[str, zarr.Array] = {}
        self._direct: dict[str, ShardSliceReader | None] = {}
        self._ptr: dict[str, np.ndarray] = {}
        self._checked: set[str] = set()
        self._files: dict[str, dict] = {}
        self.refresh()

    def refresh(self) -> None:
        """Re-read the commit records (units committed since opening become visible).

        Reads manifest.parquet (one object: every record as of the last finalize) and the records of the
        units the journal names as touched since; never lists manifest/.
        """
        seen = []
        table, changes, _ = current_catalog(self.fs, columns=OPEN_COLUMNS, on_bytes=seen.append if self.verify else None)
        if seen and not changes:  # with journal markers a finalize may be rewriting it and gtg_meta.json now
            self._check_derived(COMPACT_MANIFEST, seen[0])
        self._touched = set(changes)
        status = table.column("status").to_numpy(zero_copy_only=False)
        committed = table.filter(pa.array(status == "committed"))
        self._num_failed = int((status == "failed").sum())
        self._failed_keys = [k for k, st in zip(table.column("key").to_pylist(), status) if st == "failed"]
        keys = committed.column("key").to_pylist()
        n = committed.column("num_graphs").to_numpy().astype(np.int64)
        starts = np.concatenate([[0], np.cumsum(n)]).astype(np.int64)
        self._units = [UnitInfo(int(sc), cam, int(fr), num_graphs=int(g), row_start=int(st), num_nodes=int(nn),
                                label_hash=lh)
                       for sc, cam, fr, g, st, nn, lh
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
        self._checked = set()
        self._files = {}

    def _recorded(self, rel: str, fresh: bool = False):
        """[size, crc32c] of a store-wide file in gtg_meta.json `files` (fresh: re-read gtg_meta.json first, as a
        finalize writes the files before the metadata that records them); None when not recorded (< 2.2)."""
        if fresh:
            try:
                self.meta.files = StoreMeta.from_json(self.fs.read_bytes(META_FILE), f"{self.url}/{META_FILE}",
                                                      check_checksum=self.verify).files
            except FileNotFoundError:
                pass
        return self.meta.files.get(rel)

    def _check_derived(self, rel: str, data: bytes) -> None:
        """A store-wide file's bytes against gtg_meta.json `files` (re-read once on a mismatch); StoreError naming it."""
        from gtg_data.store.format.integrity import bytes_problem, check_bytes

        expected = self._recorded(rel)
        if expected is not None and bytes_problem(data, expected):
            expected = self._recorded(rel, fresh=True)
        check_bytes(data, expected, where=f"{self.url}/{rel}", recorded_in="gtg_meta.json")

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
            from gtg_data.store.engine.writer import records_of

            table, _, _ = current_catalog(self.fs, columns=["record"])
            self._records = records_of(table)
        return dict(self._records)

    def record(self, key) -> dict | None:
        """The commit record of one unit (one small read of manifest/<key>.json unless the whole catalogue
        was loaded by `manifest()`); None when the unit has none."""
        from gtg_data.store.format.manifest import read_entry

        key = UnitSpec.parse(key).key
        if self._records is not None:
            return self._records.get(key)
        return read_entry(self.fs, key)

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
                raise StoreError(f"{self._where(path)}, file {path}/zarr.json: array is missing (store damaged; run "
                                 "`gtg-data verify`)") from exc
            except (ValueError, TypeError) as exc:
                raise StoreError(f"{self._where(path)}, file {path}/zarr.json: unreadable array metadata ({exc}); "
                                 "store damaged, run `gtg-data verify`") from None
            self._arrays[path] = arr
        return arr

    def _where(self, path: str) -> str:
        """`unit K, array A` of an array path units/<key>/<group>/<name>."""
        from gtg_data.store.format.integrity import array_name, describe

        parts = path.split("/", 2)
        return describe(parts[1], array_name(parts[2]), None) if len(parts) == 3 else f"{self.url}: {path}"

    def _listed_files(self, path: str) -> tuple[str | None, dict]:
        """(unit key, {file relative to the array: [size, crc32c]}) of an array path units/<key>/<rel>."""
        from gtg_data.store.format.integrity import array_files

        parts = path.split("/", 2)
        files = self._unit_files(parts[1]) if len(parts) == 3 else None
        if files is None:
            return None, {}
        n = len(parts[2]) + 1
        return parts[1], {rel[n:]: v for rel, v in array_files(files, parts[2]).items()}

    def _unit_files(self, key: str) -> dict | None:
        """The `files` checksum record of a committed unit, read lazily from its own commit record
        (manifest/<key>.json, one small read per unit touched; the compacted catalogue is not loaded).
        {} for records without checksums (migrated 1.x stores); None for a unit that is not committed."""
        if key not in self._by_key:
            return None
        files = self._files.get(key)
        if files is None:
            record = self.record(key)
            if record is None:  # listed in manifest.parquet, but its own record is gone: nothing to check against
                from gtg_data.store.format.layout import manifest_path

                raise StoreError(f"unit {key}, file {self.url}/{manifest_path(key)}: its commit record is missing "
                                 "(store damaged; run `gtg-data verify`, `gtg-data repair` restores or marks it)")
            files = record.get("files") or {}
            self._files[key] = files
        return files

    def _open_array(self, path: str) -> None:
        """First read of an array: its listed files exist and (verify) match their crc32c; the direct reader
        checks each shard on its first read from the same bytes it decodes, the rest is checked here."""
        from gtg_data.store.format.integrity import array_name, check_file

        key, listed = self._listed_files(path)
        reader = ShardSliceReader.for_path(self.fs.root, path) if self.fs.local else None
        if reader is not None:
            reader.where, reader.strict = self._where(path), bool(listed)
        rel_array = path.split("/", 2)[2] if key else ""
        for rel, expected in listed.items():
            if reader is not None and self.verify and rel.startswith("c/"):
                reader.expected[rel] = expected
            else:
                check_file(self.fs, key, f"{rel_array}/{rel}", expected=expected, verify=self.verify,
                           array=array_name(rel_array))
        self._direct[path] = reader
        self._checked.add(path)

    def _rows(self, path: str, a: int | None, b: int | None) -> np.ndarray:
        """Rows a:b of the array at path: straight from the shard files where the layout allows, else zarr."""
        if path not in self._checked:
            self._open_array(path)
        reader = self._direct[path]
        if reader is not None:
            return reader.read(a, b)
        arr = self._array(path)
        try:
            return arr[a:b]
        except StoreError:
            raise
        except Exception as exc:  # noqa: BLE001 - any decode failure of a damaged file: one line naming it
            raise StoreError(f"{self._where(path)}: unreadable ({type(exc).__name__}: {exc}); store damaged, "
                             "run `gtg-data verify`") from None

    def _column_path(self, u: UnitInfo, name: str) -> str:
        if name in LABEL_COLUMNS:
            return unit_path(u.key, label_array(u.label_hash, name))
        if name in CANDIDATE_COLUMNS or name == "grasp" or name in self._extras.get(u.key, ()):
            return unit_path(u.key, candidate_array(name))
        if name == "n_inside":
            return unit_path(u.key, graph_array(name))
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
            path = unit_path(u.key, graph_array("node_ptr"))
            ptr = self._rows(path, None, None)
            bad = None
            if len(ptr) != u.num_graphs + 1:
                bad = f"{len(ptr)} offsets for {u.num_graphs} graphs"
            elif ptr[0] != 0 or ptr[-1] != u.num_nodes:
                bad = f"offsets run {ptr[0]}..{ptr[-1]}, the unit has {u.num_nodes} nodes"
            elif len(ptr) > 1 and (np.diff(ptr) < 0).any():
                bad = f"offsets decrease at graph {int(np.argmax(np.diff(ptr) < 0))}"
            if bad:
                raise StoreError(f"{self._where(path)}, file {path}: {bad} (store damaged; run `gtg-data verify`)")
            self._ptr[u.key] = ptr
        return self._ptr[u.key]

    def read_columns(self, key, names, *, start: int = 0, stop: int | None = None) -> dict[str, np.ndarray]:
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

        from gtg_data.store.format.layout import segment_path

        def load(part):
            units = groups[part]
            path = segment_path(*part)
            seg = None if any(u.key in self._touched for u in units) else read_segment(
                self.fs, *part, columns=(name,), expected=self._recorded(path) if self.verify else None,
                on_mismatch=lambda: self._recorded(path, fresh=True))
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
        def rows(name, lo, hi):
            return self._rows(unit_path(u.key, graph_array(name)), lo, hi)

        return CSRGraphs(node_xyz=rows("node_xyz", a, b), node_region=rows("node_region", a, b), nbr=rows("nbr", a, b), node_ptr=ptr - a,
                         n_inside=rows("n_inside", start, stop))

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
        parts = [self.read_columns(u.key, names, start=a, stop=b) for u, a, b in self._spans(global_start, global_stop)]
        return {n: np.concatenate([p[n] for p in parts]) if parts else np.zeros(0) for n in names}

    # ---------------------------------------------------------------- derived files
    def index(self):
        """One row per committed candidate in global order, with gid (schemas/store.md "index"), from the
        units' index parts. O(graphs): for queries use `index_dataset()` or DuckDB/polars on index/."""
        from gtg_data.store.engine.index import global_index

        return global_index(self)

    def index_dataset(self):
        """The index parts under index/ as one hive-partitioned pyarrow dataset (camera, scene partitions)."""
        from gtg_data.store.engine.index import index_dataset

        return index_dataset(self.fs)

    def stats(self) -> dict:
        """stats.json as of the last finalize (StoreError before the first)."""
        try:
            data = self.fs.read_bytes(STATS_FILE)
        except FileNotFoundError:
            raise StoreError(f"{self.url} has no {STATS_FILE}: run StoreWriter.finalize() first") from None
        if self.verify:
            self._check_derived(STATS_FILE, data)
        return json.loads(data)

    def current_stats(self) -> dict:
        """The statistics of the units committed now, summed from their partial stats (no unit data read)."""
        from gtg_data.store.engine.index import STATS_COLUMNS, StatsSum
        from gtg_data.store.format.changes import list_changes
        from gtg_data.store.format.manifest import entries_table, iter_catalog, read_entry

        changes = list_changes(self.fs)  # rows as of the last finalize, streamed, then the touched units' records
        total = StatsSum(self.meta.graph["max_nodes"])
        for chunk in iter_catalog(self.fs, columns=("key", *STATS_COLUMNS), drop=changes):
            total.add(chunk)
        touched = [e for e in (read_entry(self.fs, k) for k in changes) if e is not None]
        return total.add(entries_table(touched)).result()

    def size_bytes(self) -> int:
        """Bytes under the store root: walks every file (slow on an object store; see stored_bytes)."""
        return self.fs.size_bytes()


def open_store(url, *, verify: bool = True) -> Store:
    """Open a store for reading (StoreError if url is no store or of another major format version).

    verify: check every array's files against the manifest checksums on first read (see Store)."""
    return Store(url, verify=verify)
