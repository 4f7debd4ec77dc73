"""Writing one unit's arrays: zarr v3 arrays with the sharding codec and Blosc, plus their content hash."""

from __future__ import annotations

import asyncio
import hashlib

import numpy as np
import zarr
import zarr.api.asynchronous as zasync
import zarr.core.buffer
import zarr.storage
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
    so metadata I/O and Blosc encoding of different arrays overlap.

    On an object store (zarr FsspecStore) the arrays are encoded into memory first and uploaded with one PUT
    per file (staged_upload): zarr's own path would issue ~14 existence checks and listings per array."""

    if isinstance(zstore, zarr.storage.FsspecStore):
        staged = zarr.storage.MemoryStore()

        async def encode():
            await asyncio.gather(*(_write_one(staged, n, d, c, s, layout) for n, d, c, s in specs))

        sync(encode())
        sync(staged_upload(staged, zstore, [n for n, *_ in specs]))
        return

    async def run():
        await asyncio.gather(*(_write_one(zstore, n, d, c, s, layout) for n, d, c, s in specs))

    sync(run())


async def staged_upload(staged, zstore, arrays: list[str]) -> None:
    """Copy what zarr wrote into `staged` (a MemoryStore) to `zstore`, as zarr itself would have written it.

    Every file of the arrays is uploaded (one PUT each, concurrently); the parent groups zarr creates on the
    way are written only where absent (zarr's set_if_not_exists: an existing group, e.g. the root with its
    attributes, is never replaced), so the store holds exactly the files of a direct write."""
    prefixes = tuple(f"{a.strip('/')}/" for a in arrays)
    keys = [k async for k in staged.list()]
    own = [k for k in keys if k.startswith(prefixes)]
    parents = [k for k in keys if not k.startswith(prefixes)]
    present = await asyncio.gather(*(zstore.exists(k) for k in parents))
    proto = zarr.core.buffer.default_buffer_prototype()
    todo = own + [k for k, there in zip(parents, present) if not there]
    values = await asyncio.gather(*(staged.get(k, prototype=proto) for k in todo))
    await asyncio.gather(*(zstore.set(k, v) for k, v in zip(todo, values)))


def content_hash(arrays: dict[str, np.ndarray]) -> str:
    """sha256 (16 hex digits) over names, dtypes, shapes and bytes of arrays, in name order."""
    h = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(f"{name}:{a.dtype.str}:{a.shape};".encode())
        h.update(a.tobytes())
    return h.hexdigest()[:16]
