"""The direct shard decoder behind `Store`'s local reads: row ranges of one sharded zarr v3 array read straight
from its shard files (the layout store/format/arrays.py writes), checked as zarr checks them."""

from __future__ import annotations

import json
import os

import numpy as np

from gtg_data.errors import StoreError

_DTYPES = frozenset({"bool", "int8", "int16", "int32", "int64", "uint8", "uint16", "uint32", "uint64",
                     "float32", "float64"})  # zarr v3 data types the direct reader handles
_NO_CHUNK = 2**64 - 1  # sharding index entry of a chunk that was never written (reads as the fill value)


class ShardSliceReader:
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
        self.where = root  # message prefix naming unit and array (set by Store)
        self.strict = False  # True: a missing shard file is damage (units whose commit record lists its files)
        self.expected: dict[str, list] = {}  # shard "c/<i>/..." -> [size, crc32c] still to check on first read
        self.shard_rows, self.chunk_rows, self.tail = shard_rows, chunk_rows, tail
        self.dtype, self.fill = dtype, fill
        self.n_inner = shard_rows // chunk_rows
        self.suffix = "/0" * len(tail)  # chunk-grid coordinates of the trailing (unchunked) axes
        import google_crc32c
        from numcodecs.blosc import decompress

        # numcodecs' module-level decompress, not Blosc.decode: the codec's argument checks cost about a fifth
        # of the decode itself on these small chunks (Blosc frames carry their own typesize and shuffle);
        # whole chunks go straight to c-blosc where numcodecs exports it (_c_blosc)
        self._decompress, self._crc = decompress, google_crc32c.value
        self._c = _c_blosc()

    @classmethod
    def for_path(cls, root: str, path: str):
        """The reader of array `path` under local store `root` from its zarr.json, or None (use zarr)."""
        doc = os.path.join(root, path, "zarr.json")
        try:
            with open(doc, "rb") as fh:
                d = json.loads(fh.read())
        except OSError:
            return None  # zarr reports the missing array
        except ValueError as exc:
            raise StoreError(f"{doc}: array metadata is not valid JSON ({exc}); store damaged, run `gtg-data verify`") \
                from None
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

    def _verified_bytes(self, fd: int, size: int, rel: str, want, damaged: str) -> memoryview:
        """The whole shard file, checked against its manifest [size, crc32c] (then never checked again)."""
        want_size, want_crc = want
        if size != int(want_size):
            raise StoreError(f"{damaged}: {size} bytes, the manifest records {want_size} (store damaged; run "
                             "`gtg-data verify`)")
        data = os.pread(fd, size, 0)
        got = f"{self._crc(data):08x}"
        if len(data) != size or got != want_crc:
            raise StoreError(f"{damaged}: crc32c checksum {got} does not match the manifest's {want_crc} (store "
                             "damaged; run `gtg-data verify`)")
        self.expected.pop(rel, None)
        return memoryview(data)

    def _read_shard(self, s: int, lo: int, hi: int, out: np.ndarray) -> None:
        path = f"{self.root}/c/{s}{self.suffix}"
        damaged = f"{self.where}, file {path}"
        try:
            fd = os.open(path, os.O_RDONLY)
        except FileNotFoundError:
            if self.strict:
                raise StoreError(f"{damaged}: shard file is missing (store damaged; run `gtg-data verify`)") from None
            out[...] = self.fill  # format 1.0: zarr leaves out all-fill shards, read them as the fill value
            return
        try:
            size = os.fstat(fd).st_size
            ilen = 16 * self.n_inner + 4
            whole = None
            rel = f"c/{s}{self.suffix}"
            want = self.expected.get(rel)
            if want is not None:  # first read of this shard: check the whole file against the manifest,
                whole = self._verified_bytes(fd, size, rel, want, damaged)  # then serve this read from its bytes
            if size < ilen:
                raise StoreError(f"{damaged}: shard file has {size} bytes, less than its {ilen}-byte index "
                                 "(store damaged; run `gtg-data verify`)")
            raw = whole[size - ilen:] if whole is not None else os.pread(fd, ilen, size - ilen)
            if len(raw) != ilen or self._crc(raw[:-4]).to_bytes(4, "little") != raw[-4:]:
                raise StoreError(f"{damaged}: shard index checksum mismatch (store damaged; run `gtg-data verify`)")
            index = np.frombuffer(raw, "<u8", count=2 * self.n_inner).reshape(-1, 2)
            c0, c1 = lo // self.chunk_rows, -(-hi // self.chunk_rows)
            ent = index[c0:c1]
            present = ent[:, 0] != _NO_CHUNK
            if present.any():  # one read spanning every needed chunk (the writer stores them in order)
                f0 = int(ent[present, 0].min())
                f1 = int((ent[present, 0] + ent[present, 1]).max())
                buf = whole[f0:f1] if whole is not None else os.pread(fd, f1 - f0, f0)
                if len(buf) != f1 - f0 or f1 > size - ilen:
                    raise StoreError(f"{damaged}: shard file is truncated (store damaged; run `gtg-data verify`)")
                view = memoryview(buf)
        finally:
            os.close(fd)
        cr = self.chunk_rows
        src_base = None  # addresses for c-blosc, found at the first whole chunk
        use_c = self._c is not None and out.flags.c_contiguous and out.flags.writeable
        for j, c in enumerate(range(c0, c1)):
            r0, r1 = max(lo, c * cr), min(hi, (c + 1) * cr)
            dst = out[r0 - lo:r1 - lo]
            if not present[j]:
                if self.strict:
                    raise StoreError(f"{damaged}: chunk {c} is missing from the shard (store damaged; run "
                                     "`gtg-data verify`)")
                dst[...] = self.fill  # format 1.0: zarr left out chunks equal to the fill value
                continue
            off, n = int(ent[j, 0]) - f0, int(ent[j, 1])
            try:
                if r1 - r0 == cr and use_c:  # whole chunk: c-blosc decodes straight into the output
                    if src_base is None:
                        src_base = np.frombuffer(view, np.uint8).ctypes.data
                        dst_base, row_bytes = out.ctypes.data, out.strides[0]
                    _c_decode(self._c, src_base + off, n, dst_base + (r0 - lo) * row_bytes, dst.nbytes)
                elif r1 - r0 == cr:
                    self._decompress(view[off:off + n], dst)
                else:
                    chunk = np.frombuffer(self._decompress(view[off:off + n]), self.dtype).reshape(cr, *self.tail)
                    dst[...] = chunk[r0 - c * cr:r1 - c * cr]
            except (RuntimeError, ValueError, TypeError) as exc:
                raise StoreError(f"{damaged}: chunk {c} does not decode ({exc}); store damaged, run `gtg-data verify`") \
                    from None


_C_BLOSC = []


def _c_blosc():
    """(blosc_decompress_ctx, blosc_cbuffer_validate) of the c-blosc numcodecs is built with, through ctypes
    (the call releases the GIL, no per-call argument wrapping), or None where its module does not export them."""
    if not _C_BLOSC:
        fns = None
        try:
            import ctypes

            import numcodecs.blosc

            lib = ctypes.CDLL(numcodecs.blosc.__file__)
            dec, val = lib.blosc_decompress_ctx, lib.blosc_cbuffer_validate
            dec.argtypes, dec.restype = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_size_t, ctypes.c_int], ctypes.c_int
            val.argtypes = [ctypes.c_void_p, ctypes.c_size_t, ctypes.POINTER(ctypes.c_size_t)]
            val.restype = ctypes.c_int
            fns = (dec, val, ctypes.c_size_t, ctypes.byref)
        except (OSError, AttributeError, ImportError):
            fns = None
        _C_BLOSC.append(fns)
    return _C_BLOSC[0]


def _c_decode(c, src: int, n: int, dst: int, nbytes: int) -> None:
    """Decode the Blosc frame of n bytes at address src into the nbytes at dst: its header must promise exactly
    nbytes and fit in n bytes (checked before c-blosc reads it), and c-blosc must produce them."""
    dec, val, size_t, byref = c
    promised = size_t(0)
    if val(src, n, byref(promised)) != 0 or promised.value != nbytes:
        raise ValueError(f"Blosc header does not fit its {n} bytes or does not hold {nbytes} bytes")
    got = dec(src, dst, nbytes, 1)
    if got != nbytes:
        raise RuntimeError(f"c-blosc error {got}")
