"""columns/: the loader's `cls` and `score` of every graph, one Parquet segment per (camera, scene) partition.

The sampler and the loader need these two columns of every graph at start-up. Reading them unit by unit
costs two requests per unit (~200k on the full dataset); a segment holds a whole partition (256 frames of
one camera and scene, ~1 M graphs, ~5 MB), so start-up reads one object per partition (380 for
GraspNet-1Billion). Each segment lists the units it was built from (key, num_graphs, label_hash) in its
Parquet metadata; a reader uses it only where that list equals the store's current units of the partition,
and reads the rest from the units themselves, so a stale segment is never used. Finalize rebuilds only the
segments of touched partitions, splicing the untouched units' rows out of the old segment.
"""

from __future__ import annotations

import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from gtg_data.store.fs import StoreFS
from gtg_data.store.layout import SEGMENTS_DIR, segment_path
from gtg_data.store.parquet_bytes import read_parquet_bytes

SEGMENT_COLUMNS = ("cls", "score")
_SCHEMA = pa.schema([("cls", pa.int8()), ("score", pa.float32())])
_META_KEY = b"gtg_units"


def read_segment(fs: StoreFS, scene: int, camera: str, columns=SEGMENT_COLUMNS
                 ) -> tuple[list[tuple], dict[str, np.ndarray]] | None:
    """(units [(key, num_graphs, label_hash)], {column: values}) of a partition's segment, or None if absent.

    Only the column chunks of `columns` are read (plus the footer)."""
    try:
        data = fs.read_bytes(segment_path(scene, camera))
    except FileNotFoundError:
        return None
    table = read_parquet_bytes(data, columns=list(columns))
    units = [tuple(u) for u in json.loads((table.schema.metadata or {}).get(_META_KEY, b"[]"))]
    return units, {name: table.column(name).to_numpy() for name in columns}


def list_segment_partitions(fs: StoreFS) -> set[tuple[int, str]]:
    """(scene, camera) of every segment file under columns/ (one listing per camera folder)."""
    out = set()
    for cam_dir in fs.listdir(SEGMENTS_DIR):
        camera = cam_dir.removeprefix("camera=")
        if camera == cam_dir:
            continue
        for name in fs.listdir(f"{SEGMENTS_DIR}/{cam_dir}"):
            scene = name.removeprefix("scene=").removesuffix(".parquet")
            if scene.isdigit() and name == f"scene={scene}.parquet":
                out.add((int(scene), camera))
    return out


def write_segment(fs: StoreFS, scene: int, camera: str, units: list[tuple], columns: dict[str, np.ndarray]) -> None:
    meta = {_META_KEY: json.dumps([list(u) for u in units]).encode()}
    table = pa.table({name: pa.array(np.asarray(columns[name]), _SCHEMA.field(name).type) for name in SEGMENT_COLUMNS},
                     schema=_SCHEMA.with_metadata(meta))
    buf = pa.BufferOutputStream()
    pq.write_table(table, buf, compression="zstd")
    fs.write_bytes(segment_path(scene, camera), buf.getvalue().to_pybytes())


def update_segment(fs: StoreFS, scene: int, camera: str, units: list[tuple], touched: set[str], read_unit) -> int:
    """Rewrite one partition's segment for its committed `units` [(key, num_graphs, label_hash)] in order.

    Rows of untouched units whose (num_graphs, label_hash) did not change come from the old segment;
    the others from read_unit(key) -> {"cls", "score"}. No unit left: the segment is deleted.
    Returns the number of units read.
    """
    if not units:
        fs.delete(segment_path(scene, camera))
        return 0
    old = read_segment(fs, scene, camera)
    slices = {}
    if old is not None:
        start = 0
        for key, n, lh in old[0]:
            slices[key] = (int(n), lh, start)
            start += int(n)
    parts = {name: [] for name in SEGMENT_COLUMNS}
    read = 0
    for key, n, lh in units:
        prev = slices.get(key)
        if prev is not None and key not in touched and prev[0] == n and prev[1] == lh:
            s = prev[2]
            for name in SEGMENT_COLUMNS:
                parts[name].append(old[1][name][s:s + n])
        else:
            cols = read_unit(key)
            read += 1
            for name in SEGMENT_COLUMNS:
                a = np.asarray(cols[name])
                if len(a) != n:
                    raise ValueError(f"unit {key}: {len(a)} rows of {name!r} for {n} graphs")
                parts[name].append(a)
    write_segment(fs, scene, camera, units, {name: np.concatenate(p) for name, p in parts.items()})
    return read
