"""Writing one unit's arrays: zarr v3 arrays with the sharding codec and Blosc, plus their content hash."""

from __future__ import annotations

import asyncio
import hashlib

import numpy as np
import zarr.api.asynchronous as zasync
from zarr.codecs import BloscCodec
from zarr.core.sync import sync

from gtg_data.store.format.layout import StoreLayout


async def _write_one(zstore, name, data, chunk_rows, shard_rows, layout):
    """Create (overwrite) array `name` holding data, chunked along axis 0; the shard never exceeds the data."""
    data = np.ascontiguousarray(data)
    n = data.shape[0]
    shard = min(shard_rows, max(chunk_rows, -(-n // chunk_rows) * chunk_rows))
    tail = tuple(data.shape[1:])
    arr = await zasync.create_array(
        store=zstore, name=name, shape=data.shape, dtype=data.dtype, chunks=(chunk_rows, *tail),
        shards=(shard, *tail), compressors=BloscCodec(cname=layout.codec, clevel=layout.clevel, shuffle=layout.shuffle),
        overwrite=True, config={"write_empty_chunks": True},  # every chunk on disk: an absent one is damage
    )
    if n:
        await arr.setitem(Ellipsis, data)


def write_arrays(zstore, specs, layout: StoreLayout) -> None:
    """Write many arrays concurrently: specs = [(name, data, chunk_rows, shard_rows)]; one event-loop round trip,
    so metadata I/O and Blosc encoding of different arrays overlap."""

    async def run():
        await asyncio.gather(*(_write_one(zstore, n, d, c, s, layout) for n, d, c, s in specs))

    sync(run())


def content_hash(arrays: dict[str, np.ndarray]) -> str:
    """sha256 (16 hex digits) over names, dtypes, shapes and bytes of arrays, in name order."""
    h = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(f"{name}:{a.dtype.str}:{a.shape};".encode())
        h.update(a.tobytes())
    return h.hexdigest()[:16]
