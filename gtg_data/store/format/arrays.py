"""Writing one unit's arrays: zarr v3 arrays with the sharding codec and Blosc, plus their content hash.

`encode_arrays` encodes arrays into the exact files zarr writes for them (each array's zarr.json and its
shard files, byte for byte), without zarr's per-chunk async pipeline: a unit write then costs its Blosc
encoding plus one write (one PUT) per file, and each file's checksum comes from the bytes just encoded.
`write_arrays` is zarr's own path, kept as the reference the encoder is tested against (tests/test_store_encode.py).
"""

from __future__ import annotations

import asyncio
import hashlib
import json

import google_crc32c
import numpy as np
import zarr
import zarr.api.asynchronous as zasync
import zarr.core.buffer
import zarr.storage
from numcodecs import Blosc
from zarr.codecs import BloscCodec
from zarr.core.sync import sync

from gtg_data.store.format.layout import StoreLayout

ZARR_JSON = "zarr.json"
_SHUFFLE = {"noshuffle": Blosc.NOSHUFFLE, "shuffle": Blosc.SHUFFLE, "bitshuffle": Blosc.BITSHUFFLE}


def _shard_rows(n: int, chunk_rows: int, shard_rows: int) -> int:
    """Rows per shard of an n-row array: the layout's shard, never more than the data's whole chunks."""
    return min(shard_rows, max(chunk_rows, -(-n // chunk_rows) * chunk_rows))


async def _create(zstore, name, shape, dtype, chunk_rows, shard, layout):
    tail = tuple(shape[1:])
    return await zasync.create_array(
        store=zstore, name=name, shape=shape, dtype=dtype, chunks=(chunk_rows, *tail),
        shards=(shard, *tail), compressors=BloscCodec(cname=layout.codec, clevel=layout.clevel, shuffle=layout.shuffle),
        overwrite=True, config={"write_empty_chunks": True},  # every chunk on disk: an absent one is damage
    )


async def _write_one(zstore, name, data, chunk_rows, shard_rows, layout):
    """Create (overwrite) array `name` holding data, chunked along axis 0; the shard never exceeds the data."""
    data = np.ascontiguousarray(data)
    shard = _shard_rows(data.shape[0], chunk_rows, shard_rows)
    arr = await _create(zstore, name, data.shape, data.dtype, chunk_rows, shard, layout)
    if data.shape[0]:
        await arr.setitem(Ellipsis, data)


def write_arrays(zstore, specs, layout: StoreLayout) -> None:
    """Write many arrays through zarr, concurrently: specs = [(name, data, chunk_rows, shard_rows)].

    The reference of `encode_arrays` (same files, byte for byte); on an object store (zarr FsspecStore) the
    arrays are encoded into memory first and uploaded with one PUT per file (staged_upload)."""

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


# ---------------------------------------------------------------- the direct encoder
_TEMPLATES: dict[tuple, dict] = {}


def _template(dtype: np.dtype, tail: tuple, chunk_rows: int, layout: StoreLayout) -> dict:
    """zarr's zarr.json document of an array of this dtype, row tail and chunking (made by zarr once per process)."""
    key = (dtype.str, tail, chunk_rows, layout.codec, layout.clevel, layout.shuffle)
    doc = _TEMPLATES.get(key)
    if doc is None:
        staged = zarr.storage.MemoryStore()
        sync(_create(staged, "a", (chunk_rows, *tail), dtype, chunk_rows, chunk_rows, layout))
        proto = zarr.core.buffer.default_buffer_prototype()
        doc = json.loads(sync(staged.get(f"a/{ZARR_JSON}", prototype=proto)).to_bytes())
        (shard_codec,) = doc["codecs"]
        if (shard_codec["name"] != "sharding_indexed" or shard_codec["configuration"]["index_location"] != "end"
                or [c["name"] for c in shard_codec["configuration"]["codecs"]] != ["bytes", "blosc"]
                or [c["name"] for c in shard_codec["configuration"]["index_codecs"]] != ["bytes", "crc32c"]
                or doc["fill_value"] not in (0, False) or doc["chunk_key_encoding"]["configuration"]["separator"] != "/"):
            raise RuntimeError(f"zarr {zarr.__version__} writes arrays this encoder does not reproduce: {doc}")
        _TEMPLATES[key] = doc
    return doc


def group_document() -> bytes:
    """The zarr.json of a group without attributes, as zarr writes it (the unit's sub-groups)."""
    from zarr.core.group import GroupMetadata

    proto = zarr.core.buffer.default_buffer_prototype()
    return GroupMetadata().to_buffer_dict(proto)[ZARR_JSON].to_bytes()


def _array_document(doc: dict, shape: tuple, shard: int) -> bytes:
    d = dict(doc, shape=list(shape))
    d["chunk_grid"] = {**doc["chunk_grid"], "configuration": {"chunk_shape": [shard, *shape[1:]]}}
    return json.dumps(d, allow_nan=True, indent=zarr.config.get("json_indent")).encode()


def _shard_file(block: np.ndarray, chunk_rows: int, chunks: int, codec: Blosc) -> bytes:
    """One shard: its chunks Blosc-encoded in order (the one the data ends in padded with the fill value 0), then
    the index, (offset, nbytes) uint64 little-endian per chunk, and the index's crc32c. Chunks wholly past the
    data (the last shard of a long array) are absent, as zarr leaves them: offset and nbytes 2**64 - 1."""
    parts, index, offset = [], np.full((chunks, 2), np.iinfo(np.uint64).max, "<u8"), 0
    for j in range(min(chunks, -(-len(block) // chunk_rows))):
        piece = block[j * chunk_rows:(j + 1) * chunk_rows]
        if len(piece) < chunk_rows:
            full = np.zeros((chunk_rows, *block.shape[1:]), block.dtype)
            full[:len(piece)] = piece
            piece = full
        enc = codec.encode(piece.reshape(-1).view(np.uint8))
        parts.append(enc)
        index[j] = offset, len(enc)
        offset += len(enc)
    idx = index.tobytes()
    parts.append(idx)
    parts.append(np.uint32(google_crc32c.value(idx)).astype("<u4").tobytes())
    return b"".join(parts)


def encode_array(name: str, data, chunk_rows: int, shard_rows: int, layout: StoreLayout) -> dict[str, bytes]:
    """{path: bytes} of the files zarr writes for array `name` holding data (its zarr.json and shard files)."""
    a = np.asarray(data)
    dtype = a.dtype.newbyteorder("<") if a.dtype.itemsize > 1 else a.dtype
    a = np.ascontiguousarray(a, dtype=dtype)
    n, tail = a.shape[0], tuple(a.shape[1:])
    shard = _shard_rows(n, chunk_rows, shard_rows)
    doc = _template(a.dtype, tail, chunk_rows, layout)
    name = name.strip("/")
    out = {f"{name}/{ZARR_JSON}": _array_document(doc, a.shape, shard)}
    if not n:
        return out
    codec = Blosc(cname=layout.codec, clevel=layout.clevel, shuffle=_SHUFFLE[layout.shuffle], blocksize=0,
                  typesize=a.dtype.itemsize)
    zeros = "/0" * len(tail)
    for s in range(-(-n // shard)):
        out[f"{name}/c/{s}{zeros}"] = _shard_file(a[s * shard:(s + 1) * shard], chunk_rows, shard // chunk_rows, codec)
    return out


def encode_arrays(specs, layout: StoreLayout) -> dict[str, bytes]:
    """{path: bytes} of every file of the arrays specs = [(name, data, chunk_rows, shard_rows)], byte for byte as
    zarr writes them (parent groups not included: see group_document)."""
    out = {}
    for name, data, chunk_rows, shard_rows in specs:
        out.update(encode_array(name, data, chunk_rows, shard_rows, layout))
    return out


def content_hash(arrays: dict[str, np.ndarray]) -> str:
    """sha256 (16 hex digits) over names, dtypes, shapes and bytes of arrays, in name order."""
    h = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(f"{name}:{a.dtype.str}:{a.shape};".encode())
        h.update(a.tobytes())
    return h.hexdigest()[:16]
