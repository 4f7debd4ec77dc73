"""Writing one unit's arrays: zarr v3 arrays with the sharding codec and Blosc, plus their content hash."""

from __future__ import annotations

import hashlib

import numpy as np
import zarr
from zarr.codecs import BloscCodec

from gtg_data.store.layout import StoreLayout


def write_array(zstore, name: str, data: np.ndarray, chunk_rows: int, shard_rows: int, layout: StoreLayout):
    """Create (overwrite) array `name` holding data, chunked along axis 0; the shard never exceeds the data."""
    data = np.ascontiguousarray(data)
    n = data.shape[0]
    shard = min(shard_rows, max(chunk_rows, -(-n // chunk_rows) * chunk_rows))
    tail = tuple(data.shape[1:])
    arr = zarr.create_array(
        store=zstore,
        name=name,
        shape=data.shape,
        dtype=data.dtype,
        chunks=(chunk_rows, *tail),
        shards=(shard, *tail),
        compressors=BloscCodec(cname=layout.codec, clevel=layout.clevel, shuffle=layout.shuffle),
        overwrite=True,
    )
    if n:
        arr[...] = data
    return arr


def content_hash(arrays: dict[str, np.ndarray]) -> str:
    """sha256 (16 hex digits) over names, dtypes, shapes and bytes of arrays, in name order."""
    h = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(f"{name}:{a.dtype.str}:{a.shape};".encode())
        h.update(a.tobytes())
    return h.hexdigest()[:16]
