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

from gtg_data.store.format.fs import StoreFS
from gtg_data.store.format.layout import SEGMENTS_DIR, segment_path

SEGMENT_COLUMNS = ("cls", "score")
_SCHEMA = pa.schema([("cls", pa.int8()), ("score", pa.float32())])
_META_KEY = b"gtg_units"


def read_segment(fs: StoreFS, scene: int, camera: str, *, columns=SEGMENT_COLUMNS, expected=None,
                 on_mismatch=None) -> tuple[list[tuple], dict[str, np.ndarray]] | None:
    """(units [(key, num_graphs, label_hash)], {column: values}) of a partition's segment, or None if absent.

    The whole file is read and checked against `expected` [size, crc32c] (gtg_meta.json `files`) when given:
    a mismatch calls on_mismatch() for a fresh expectation (a finalize may have just rewritten both) and
    then is a StoreError naming the file; so is a file that does not parse (page checksums verified)."""
    from gtg_data.store.format.integrity import bytes_problem, check_bytes
    from gtg_data.store.format.partials import parquet_table

    path = segment_path(scene, camera)
    try:
        data = fs.read_bytes(path)
    except FileNotFoundError:
        return None
    where = f"{fs.url}/{path}"
    if expected is not None and bytes_problem(data, expected) and on_mismatch is not None:
        expected = on_mismatch()
    check_bytes(data, expected, where=where, recorded_in="gtg_meta.json")
    table = parquet_table(data, where, columns=list(columns))
    try:
        units = [tuple(u) for u in json.loads((table.schema.metadata or {}).get(_META_KEY, b"[]"))]
    except (ValueError, TypeError) as exc:
        from gtg_data.errors import StoreError

        raise StoreError(f"{where}: unit list in its metadata is unreadable ({exc}); store damaged") from None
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


def write_segment(fs: StoreFS, scene: int, camera: str, *, units: list[tuple], columns: dict[str, np.ndarray]) -> list:
    """Write a partition's segment; returns its [size, crc32c] (recorded in gtg_meta.json `files`)."""
    from gtg_data.store.format.integrity import file_checksum

    meta = {_META_KEY: json.dumps([list(u) for u in units]).encode()}
    table = pa.table({name: pa.array(np.asarray(columns[name]), _SCHEMA.field(name).type) for name in SEGMENT_COLUMNS},
                     schema=_SCHEMA.with_metadata(meta))
    buf = pa.BufferOutputStream()
    pq.write_table(table, buf, compression="zstd", write_page_checksum=True)
    data = buf.getvalue().to_pybytes()
    fs.write_bytes(segment_path(scene, camera), data)
    return file_checksum(data)


def update_segment(fs: StoreFS, scene: int, camera: str, *, units: list[tuple], touched, read_unit,
                   expected=None) -> tuple[int, list | None]:
    """Rewrite one partition's segment for its committed `units` [(key, num_graphs, label_hash)] in order.

    Rows of untouched units whose (num_graphs, label_hash) did not change come from the old segment (checked
    against `expected`, its recorded [size, crc32c]); the others from read_unit(key) -> {"cls", "score"}.
    No unit left: the segment is deleted. Returns (units read, the new segment's [size, crc32c] or None).
    """
    if not units:
        fs.delete(segment_path(scene, camera))
        return 0, None
    old = read_segment(fs, scene, camera, expected=expected) if touched is not None else None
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
        if prev is not None and touched is not None and key not in touched and prev[0] == n and prev[1] == lh:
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
    checksum = write_segment(fs, scene, camera, units=units, columns={name: np.concatenate(p) for name, p in parts.items()})
    return read, checksum
