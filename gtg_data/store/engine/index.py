"""The store-wide derived files: stats.json summed from per-unit partial stats, and the global index table.

Nothing here reads unit arrays: statistics come from the partial stats in the commit records
(manifest.parquet), the index from the per-unit Parquet parts (index/, hive-partitioned).
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from gtg_data.cameras import CAMERAS
from gtg_data.errors import SchemaError
from gtg_data.label_classes import CLASS_NAMES
from gtg_data.store.format.layout import INDEX_DIR, SOURCES
from gtg_data.store.format.partials import SCORE_BIN_EDGES

INDEX_COLUMNS = ("gid", "unit", "row", "scene", "frame", "camera", "object_id", "cls", "score", "mu_min",
                 "source", "node_start", "num_nodes", "n_inside")
STATS_COLUMNS = ("camera", "status", "num_graphs", "num_nodes", "collision", "low_quality", "feasible",
                 "source_counts", "score_histogram", "nodes_histogram", "nodes_min", "nodes_max", "inside_total")


def _list_matrix(col, width: int, what: str) -> np.ndarray:
    """(rows, width) int64 matrix of a list<int64> column whose lists all have `width` entries."""
    lengths = pc.list_value_length(col).to_numpy(zero_copy_only=False)
    if len(lengths) and (lengths != width).any():
        raise SchemaError("manifest.parquet", f"{what}: a committed unit has {int(lengths[lengths != width][0])} "
                                              f"entries, expected {width}")
    return pc.list_flatten(col).to_numpy(zero_copy_only=False).astype(np.int64).reshape(len(lengths), width)


class StatsSum:
    """stats.json as a running sum over chunks of commit records (manifest.parquet rows, STATS_COLUMNS).

    Finalize feeds it the merged manifest one row group at a time, so the statistics of any number of units
    are summed in the memory of one chunk.
    """

    def __init__(self, max_nodes: int):
        self.max_nodes = int(max_nodes)
        classes = len(CLASS_NAMES)
        self.committed = self.failed = self.graphs = self.nodes = self.inside = self.empty = 0
        self.class_counts = {c: np.zeros(classes, np.int64) for c in ("all", *CAMERAS)}
        self.score_h = {c: np.zeros(len(SCORE_BIN_EDGES) - 1, np.int64) for c in CAMERAS}
        self.nodes_h = np.zeros(self.max_nodes + 1, np.int64)
        self.sources = np.zeros(len(SOURCES), np.int64)
        self.nodes_min: int | None = None
        self.nodes_max: int | None = None

    def add(self, table: pa.Table) -> StatsSum:
        status = table.column("status").to_numpy(zero_copy_only=False)
        self.failed += int((status == "failed").sum())
        t = table.filter(pa.array(status == "committed"))
        if not len(t):
            return self
        cam = t.column("camera").to_numpy(zero_copy_only=False)
        graphs = t.column("num_graphs").to_numpy().astype(np.int64)
        cc = np.stack([t.column(name).to_numpy().astype(np.int64) for name in CLASS_NAMES.values()], axis=1)
        score_h = _list_matrix(t.column("score_histogram"), len(SCORE_BIN_EDGES) - 1, "score_histogram")
        nodes_h = _list_matrix(t.column("nodes_histogram"), self.max_nodes + 1, "nodes_histogram")
        self.sources += _list_matrix(t.column("source_counts"), len(SOURCES), "source_counts").sum(axis=0)
        self.committed += len(t)
        self.graphs += int(graphs.sum())
        self.nodes += int(t.column("num_nodes").to_numpy().astype(np.int64).sum())
        self.inside += int(t.column("inside_total").to_numpy().astype(np.int64).sum())
        self.nodes_h += nodes_h.sum(axis=0)
        self.class_counts["all"] += cc.sum(axis=0)
        for c in CAMERAS:
            self.class_counts[c] += cc[cam == c].sum(axis=0)
            self.score_h[c] += score_h[cam == c].sum(axis=0)
        has = graphs > 0
        if has.any():
            lo, hi = int(t.column("nodes_min").to_numpy()[has].min()), int(t.column("nodes_max").to_numpy()[has].max())
            self.nodes_min = lo if self.nodes_min is None else min(self.nodes_min, lo)
            self.nodes_max = hi if self.nodes_max is None else max(self.nodes_max, hi)
        return self

    def result(self) -> dict:
        n, total = self.graphs, self.nodes
        names = list(CLASS_NAMES.values())
        return {
            "units": {"committed": int(self.committed), "failed": int(self.failed)},
            "graphs": int(n),
            "class_counts": {c: {name: int(v[i]) for i, name in enumerate(names)} for c, v in self.class_counts.items()},
            "source_counts": {name: int(self.sources[i]) for i, name in enumerate(SOURCES)},
            "score_histogram": {"bin_edges": SCORE_BIN_EDGES.tolist(),
                                **{c: self.score_h[c].astype(int).tolist() for c in CAMERAS}},
            "nodes_per_graph": {
                "total": int(total),
                "min": self.nodes_min or 0,
                "max": self.nodes_max or 0,
                "mean": total / n if n else 0.0,
                "mean_inside": self.inside / n if n else 0.0,
                "mean_outside": (total - self.inside) / n if n else 0.0,
                "empty_graphs": int(self.nodes_h[0]),
                "histogram": self.nodes_h.astype(int).tolist(),
            },
        }


def stats_from_catalog(table: pa.Table, max_nodes: int) -> dict:
    """stats.json from the commit records (manifest.parquet rows): sums of the units' partial stats."""
    return StatsSum(max_nodes).add(table).result()


def index_dataset(fs, *, paths=None):
    """The hive-partitioned index parts as one pyarrow dataset (all of index/, or the given part paths)."""
    import pyarrow.dataset as ds
    import pyarrow.fs as pafs

    part = ds.partitioning(pa.schema([("camera", pa.string()), ("scene", pa.int16())]), flavor="hive")
    base = fs.path(INDEX_DIR)
    # a local store is scanned with Arrow's own file system: an fsspec one wraps every read in Python
    # buffers, which Arrow's I/O threads may release after the scan, racing interpreter exit (parquet_bytes.py)
    filesystem = pafs.LocalFileSystem() if fs.local else fs.fs
    if paths is None:
        return ds.dataset(base, format="parquet", filesystem=filesystem, partitioning=part)
    return ds.dataset([fs.path(p) for p in paths], format="parquet", filesystem=filesystem, partitioning=part,
                      partition_base_dir=base)


def global_index(store) -> pa.Table:
    """One row per committed candidate in global order (columns INDEX_COLUMNS), from the units' index parts."""
    from gtg_data.store.format.layout import index_part_path

    units = [u for u in store.units if u.num_graphs]
    if not units:
        return pa.table({name: pa.array([], t) for name, t in _index_types().items()})
    if getattr(store, "verify", False):  # each part checked against its commit record's `index_part`
        table = _checked_parts(store, units)
    else:
        table = index_dataset(store.fs, paths=[index_part_path(u.key) for u in units]).to_table()
    keys = [u.key for u in units]
    uidx = pc.index_in(table.column("unit"), pa.array(keys)).to_numpy().astype(np.int64)
    row = table.column("row").to_numpy().astype(np.int64)
    starts = np.array([u.row_start for u in units], np.int64)
    gid = starts[uidx] + row
    perm = np.argsort(gid, kind="stable")
    table = table.take(pa.array(perm))
    gid = gid[perm]
    cam_codes = pc.index_in(table.column("camera"), pa.array(list(CAMERAS))).to_numpy().astype(np.uint8)
    cols = {"gid": pa.array(gid, pa.int64()), "unit": pc.dictionary_encode(table.column("unit")),
            "camera": pa.array(cam_codes, pa.uint8())}
    types = _index_types()
    return pa.table({name: cols[name] if name in cols else table.column(name).cast(types[name])
                     for name in INDEX_COLUMNS})


def _checked_parts(store, units) -> pa.Table:
    """The units' index parts with their partition columns, each checked against its record's checksum."""
    from concurrent.futures import ThreadPoolExecutor

    from gtg_data.store.format.partials import read_index_part

    def one(u):
        record = store.record(u.key) or {}
        t = read_index_part(store.fs, u.key, expected=record.get("index_part"))
        n = len(t)
        return t.append_column("camera", pa.array([u.camera] * n, pa.string())).append_column(
            "scene", pa.array(np.full(n, u.scene, np.int16)))

    with ThreadPoolExecutor(max_workers=8) as pool:
        return pa.concat_tables(list(pool.map(one, units)))


def _index_types() -> dict:
    return {"gid": pa.int64(), "unit": pa.dictionary(pa.int32(), pa.string()), "row": pa.int32(), "scene": pa.int16(),
            "frame": pa.int16(), "camera": pa.uint8(), "object_id": pa.int32(), "cls": pa.int8(),
            "score": pa.float32(), "mu_min": pa.float32(), "source": pa.uint8(), "node_start": pa.int64(),
            "num_nodes": pa.int16(), "n_inside": pa.int16()}
