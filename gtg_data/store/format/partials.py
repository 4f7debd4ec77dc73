"""What a unit contributes to the store-wide files, computed once when it commits: its index part and partial stats.

Format 2 (schemas/store.md) never re-reads every unit to build the index or the statistics: each unit's
index rows are written as their own Parquet part (`index/camera=../scene=../part-<key>.parquet`) and its
partial statistics (score histogram, source counts, nodes-per-graph histogram) travel in its commit record,
so finalize only sums small per-unit records.
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from gtg_data.store.format.fs import StoreFS
from gtg_data.store.format.layout import SOURCES, UnitSpec, index_part_path

# score histogram: bins of 0.05 centred on -1.0, -0.95, ..., 1.0, so the -1 and -0.5 spikes get their own bin
SCORE_BIN_EDGES = np.round(np.linspace(-1.025, 1.025, 42), 3)

# columns of an index part, in file order; camera and scene are the hive partition keys (from the path)
PART_SCHEMA = pa.schema([
    ("unit", pa.string()), ("row", pa.int32()), ("frame", pa.int16()), ("object_id", pa.int32()),
    ("cls", pa.int8()), ("score", pa.float32()), ("mu_min", pa.float32()), ("source", pa.uint8()),
    ("node_start", pa.int64()), ("num_nodes", pa.int16()), ("n_inside", pa.int16()),
])
LABEL_PART_COLUMNS = ("object_id", "cls", "score", "mu_min")  # the part columns a relabel replaces


def unit_index_table(unit, labels: dict[str, np.ndarray], *, source: np.ndarray, node_ptr: np.ndarray,
                     n_inside: np.ndarray) -> pa.Table:
    """The index rows of one unit (schema PART_SCHEMA): one row per candidate, in row order."""
    spec = UnitSpec.parse(unit)
    ptr = np.asarray(node_ptr, np.int64)
    n = len(ptr) - 1
    cols = {
        "unit": pa.array([spec.key] * n, pa.string()) if n else pa.array([], pa.string()),
        "row": np.arange(n, dtype=np.int32), "frame": np.full(n, spec.frame, np.int16),
        "object_id": np.asarray(labels["object_id"], np.int32), "cls": np.asarray(labels["cls"], np.int8),
        "score": np.asarray(labels["score"], np.float32), "mu_min": np.asarray(labels["mu_min"], np.float32),
        "source": np.asarray(source, np.uint8), "node_start": ptr[:-1], "num_nodes": np.diff(ptr).astype(np.int16),
        "n_inside": np.asarray(n_inside, np.int16),
    }
    return pa.table({f.name: pa.array(cols[f.name], f.type) for f in PART_SCHEMA}, schema=PART_SCHEMA)


def relabel_index_table(table: pa.Table, labels: dict[str, np.ndarray]) -> pa.Table:
    """An index part with its label columns replaced (a relabel changes nothing else)."""
    for name in LABEL_PART_COLUMNS:
        i = table.schema.get_field_index(name)
        table = table.set_column(i, PART_SCHEMA.field(name), pa.array(np.asarray(labels[name]),
                                                                       PART_SCHEMA.field(name).type))
    return table


def table_bytes(table: pa.Table) -> bytes:
    """A Parquet file of the table (zstd, with page checksums, so a flipped byte fails its page's crc on read)."""
    buf = pa.BufferOutputStream()
    pq.write_table(table, buf, compression="zstd", write_page_checksum=True)
    return buf.getvalue().to_pybytes()


def write_index_part(fs: StoreFS, unit, table: pa.Table | bytes) -> list:
    """Write a unit's index part (one PUT; a temporary file + rename on local disks); returns its [size, crc32c]
    (the commit record's `index_part`)."""
    from gtg_data.store.format.integrity import file_checksum

    data = table if isinstance(table, bytes) else table_bytes(table)
    fs.write_bytes(index_part_path(unit), data)
    return file_checksum(data)


def parquet_table(data: bytes, where: str, *, columns=None) -> pa.Table:
    """Parse a Parquet file of the store (page checksums verified); StoreError naming `where` when it does not read."""
    from gtg_data.errors import StoreError
    from gtg_data.store.format.parquet_bytes import read_parquet_bytes

    try:
        return read_parquet_bytes(data, columns=columns)
    except (OSError, pa.ArrowException, ValueError, KeyError) as exc:
        raise StoreError(f"{where}: unreadable Parquet ({type(exc).__name__}: {exc}); store damaged, run "
                         "`gtg-data verify`, `gtg-data repair` rebuilds it") from None


def read_index_part(fs: StoreFS, unit, *, columns=None, expected=None) -> pa.Table:
    """A unit's index part (only `columns` when given), checked against its commit record's `index_part`
    [size, crc32c] when given; StoreError naming the file when damaged."""
    from gtg_data.store.format.integrity import check_bytes

    path = index_part_path(unit)
    data = fs.read_bytes(path)
    where = f"{fs.url}/{path}"
    check_bytes(data, expected, where=where, recorded_in="the commit record")
    return parquet_table(data, where, columns=columns)


def partial_stats(cls: np.ndarray, score: np.ndarray, *, source: np.ndarray, node_ptr: np.ndarray,
                  n_inside: np.ndarray, max_nodes: int) -> dict:
    """A unit's share of stats.json (summed by finalize): histograms and node totals (manifest `partial_stats`)."""
    nodes = np.diff(np.asarray(node_ptr, np.int64))
    return {
        "score_histogram": np.histogram(np.asarray(score, np.float32), SCORE_BIN_EDGES)[0].astype(int).tolist(),
        "source_counts": np.bincount(np.asarray(source, np.int64), minlength=len(SOURCES))[:len(SOURCES)]
        .astype(int).tolist(),
        "nodes_histogram": np.bincount(nodes, minlength=int(max_nodes) + 1).astype(int).tolist(),
        "nodes_min": int(nodes.min()) if len(nodes) else 0,
        "nodes_max": int(nodes.max()) if len(nodes) else 0,
        "inside_total": int(np.asarray(n_inside, np.int64).sum()),
    }


def relabelled_partial_stats(old: dict, score: np.ndarray) -> dict:
    """Partial stats after a relabel: only the score histogram changes (nodes and sources are the graphs')."""
    return {**old, "score_histogram": np.histogram(np.asarray(score, np.float32), SCORE_BIN_EDGES)[0]
            .astype(int).tolist()}
