"""Round cache: the selected graphs of one redraw round, read once from the store and kept compact on disk.

A rebalanced epoch set is scattered over the whole store (every block holding a feasible graph must be
read), so streaming it straight from the store reads far more rows than it delivers. The set only changes
every `resample_every` epochs: each shard reads its store blocks once per round, in storage order, keeps
the selected graphs as compact CSR in memory-mapped files, and every epoch of the round shuffles and reads
those (blocks of the cache + bounded in-memory shuffle). Process memory stays bounded (the OS page cache
holds the files); the files live in a private temporary folder removed when the stream is collected.
"""

from __future__ import annotations

import json
import os
import shutil
import threading
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from gtg_data.graphs.csr import CSRGraphs, _plain


def window_rows(n_rows: int, block_rows: int, shuffle_buffer: int, rng: np.random.Generator) -> list[np.ndarray]:
    """Rows 0..n-1 in block-shuffled windows: blocks of `block_rows` shuffled, grouped into windows of
    `shuffle_buffer` rows (at least one block), rows permuted inside each window."""
    if n_rows == 0:
        return []
    nb = -(-n_rows // block_rows)
    order = rng.permutation(nb)
    per_win = max(1, shuffle_buffer // block_rows)
    out = []
    for w in range(0, nb, per_win):
        blocks = np.sort(order[w:w + per_win])  # read in ascending (storage) order
        starts = blocks * block_rows
        counts = np.minimum(starts + block_rows, n_rows) - starts
        rows = np.repeat(starts, counts) + (np.arange(int(counts.sum())) - np.repeat(np.cumsum(counts) - counts, counts))
        out.append(rows[rng.permutation(len(rows))])
    return out


class RoundCache:
    """Compact CSR of one shard's graphs of one round, memory-mapped from `directory`."""

    FILES = ("xyz", "region", "nbr", "ptr", "ids")

    def __init__(self, directory: Path):
        self.directory = Path(directory)
        meta = json.loads((self.directory / "meta.json").read_text())
        m, n, k = meta["nodes"], meta["graphs"], meta["k"]
        d = self.directory
        self.ids = np.fromfile(d / "ids.bin", dtype=np.int64)
        ptr = np.fromfile(d / "ptr.bin", dtype=np.int64)
        if len(self.ids) != n or len(ptr) != n + 1:
            raise OSError(f"loader cache {d} is damaged")
        def mm(name, dt, shape):
            return (np.memmap(d / f"{name}.bin", dtype=dt, mode="r", shape=shape)
                      if m else np.zeros(shape, dt))
        self.csr = CSRGraphs(node_xyz=mm("xyz", np.float32, (m, 3)), node_region=mm("region", np.uint8, (m,)), nbr=mm("nbr", np.uint8, (m, k)), node_ptr=ptr)

    @classmethod
    def build(cls, store, ids: np.ndarray, *, block_starts: np.ndarray, block_stops: np.ndarray, directory: Path,
              k: int, prefetch: bool = True, threads: int = 2) -> RoundCache:
        """Read the blocks holding `ids` (sorted) once and write their graphs compactly (see RoundCacheBuild)."""
        return RoundCacheBuild(store, ids, block_starts=block_starts, block_stops=block_stops, directory=directory,
                               k=k, threads=threads if prefetch else 0).finish()


def auto_read_threads(store) -> int:
    """read_threads = 0: one reader per core (at most 8) for a local store, 16 for an object store (its reads are
    round trips: concurrent GETs hide their latency)."""
    remote = bool(getattr(getattr(store, "fs", None), "object_store", False))
    return 16 if remote else max(1, min(8, os.cpu_count() or 1))


class RoundCacheBuild:
    """The build of one round cache: every store block holding selected graphs is read once, whole, and its
    selected graphs are gathered straight into their place in the cache's preallocated memory-mapped arrays.

    The node count of every selected graph is known first (the stores' node offsets, a small read per unit),
    so each block's place in the cache is fixed before any node data is read: `threads` readers decode and
    gather blocks in any order (Blosc, crc32c and the gather release the GIL; on an object store the reads
    are concurrent GETs), and the cache is byte for byte the serial build's. Blocks are read in the order
    `row_order` (cache rows, as the first epoch delivers them) first needs them; `wait_rows` blocks until given cache rows are
    written, so the first epoch's batches are densified while later blocks are still being read. threads=0
    reads in the calling thread, lazily, inside `wait_rows`/`finish`. The cache's files appear under
    `directory` only once complete (`finish`)."""

    def __init__(self, store, ids: np.ndarray, *, block_starts: np.ndarray, block_stops: np.ndarray,
                 directory: Path, k: int, threads: int = 2, row_order: np.ndarray | None = None):
        self.store, self.k = store, int(k)
        self.ids = np.asarray(ids, np.int64)
        self.directory = Path(directory)
        self.tmp = self.directory.with_name(self.directory.name + f".tmp{os.getpid()}")
        shutil.rmtree(self.tmp, ignore_errors=True)
        self.tmp.mkdir(parents=True)
        blk = np.searchsorted(block_starts, self.ids, side="right") - 1
        self.used, cuts = np.unique(blk, return_index=True)
        self.cuts = np.append(cuts, len(self.ids)).astype(np.int64)  # cache rows of used block i: cuts[i]:cuts[i+1]
        self.starts = np.asarray(block_starts, np.int64)[self.used]
        self.stops = np.asarray(block_stops, np.int64)[self.used]
        nu = len(self.used)
        self.order = np.arange(nu)
        if row_order is not None and len(row_order):  # blocks by first need, then any the order never reads
            blocks = self.blocks_of(np.asarray(row_order, np.int64))
            _, first = np.unique(blocks, return_index=True)
            need = blocks[np.sort(first)]
            self.order = np.concatenate([need, np.setdiff1d(self.order, need)])
        threads = max(0, int(threads)) if nu > 1 else 0
        self._pool = ThreadPoolExecutor(max_workers=threads, thread_name_prefix="gtg-cache") if threads else None
        self._cond = threading.Condition()
        self._done = np.zeros(nu, bool)
        self._error: BaseException | None = None
        self._next = 0  # serial build: position in `order` of the next block to read
        self._finished = None
        try:
            self._layout()
        except BaseException:
            self.abort()
            raise
        if self._pool is not None:
            self._futures = [self._pool.submit(self._task, int(i)) for i in self.order]

    def _sel(self, i: int) -> np.ndarray:
        return np.ascontiguousarray(self.ids[self.cuts[i]:self.cuts[i + 1]] - self.starts[i], np.int64)

    def _layout(self) -> None:
        """Node counts of the selected graphs -> ptr, and the cache files at their final sizes, memory-mapped."""
        def counts(i):
            n = self.store.read_rows_columns(int(self.starts[i]), int(self.stops[i]), ["num_nodes"])["num_nodes"]
            return np.asarray(n, np.int64)[self._sel(i)]

        nu = len(self.used)
        parts = list(self._pool.map(counts, range(nu))) if self._pool is not None else [counts(i) for i in range(nu)]
        self.ptr = np.zeros(len(self.ids) + 1, np.int64)
        if parts:
            np.cumsum(np.concatenate(parts), out=self.ptr[1:])
        self.nodes = int(self.ptr[-1])
        shapes = {"xyz": (np.float32, (self.nodes, 3)), "region": (np.uint8, (self.nodes,)),
                  "nbr": (np.uint8, (self.nodes, self.k))}
        self.arrays, self._fds = {}, {}
        for name, (dt, shape) in shapes.items():
            path = self.tmp / f"{name}.bin"
            self._fds[name] = fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_TRUNC, 0o600)
            os.ftruncate(fd, int(np.prod(shape)) * np.dtype(dt).itemsize)
            # read through a map of the file (the first epoch's batches, as the blocks land), written with pwrite
            # from each reader's reused buffers: page faults on a fresh shared map would cost more than the copy
            self.arrays[name] = np.memmap(path, dtype=dt, mode="r", shape=shape) if self.nodes else np.zeros(shape, dt)
        self.csr = CSRGraphs(node_xyz=self.arrays["xyz"], node_region=self.arrays["region"], nbr=self.arrays["nbr"],
                             node_ptr=self.ptr)
        self._local = threading.local()

    def _buffers(self, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """This thread's gather buffers for n nodes (reused across blocks)."""
        buf = getattr(self._local, "buf", None)
        if buf is None or len(buf[1]) < n:
            m = max(n, 1 << 16)
            buf = self._local.buf = (np.empty((m, 3), np.float32), np.empty(m, np.uint8), np.empty((m, self.k), np.uint8))
        return buf[0][:n], buf[1][:n], buf[2][:n]

    def _write(self, name: str, data: np.ndarray, node: int) -> None:
        view = memoryview(data).cast("B")
        off = node * (data.nbytes // max(1, len(data)))
        while len(view):
            done = os.pwrite(self._fds[name], view, off)
            view, off = view[done:], off + done

    def _read(self, i: int) -> None:
        """Block i: read from the store, its selected graphs gathered and written to their place in the cache."""
        from gtg_data.loader.kernels import gather_into_kernel

        csr = self.store.read_rows(int(self.starts[i]), int(self.stops[i]))
        a, b = int(self.ptr[self.cuts[i]]), int(self.ptr[self.cuts[i + 1]])
        if b > a:
            xyz, region, nbr = self._buffers(b - a)
            got = gather_into_kernel(_plain(csr.node_xyz), _plain(csr.node_region), _plain(csr.nbr),
                                     np.ascontiguousarray(csr.node_ptr, np.int64), self._sel(i), xyz, region, nbr)
            if got != b - a:
                raise OSError(f"loader cache: store rows {self.starts[i]}..{self.stops[i]} hold {got} nodes of the "
                              f"selected graphs, their node offsets {b - a}")
            self._write("xyz", xyz, a)
            self._write("region", region, a)
            self._write("nbr", nbr, a)

    def _task(self, i: int) -> None:
        try:
            if self._error is None:
                self._read(i)
        except BaseException as exc:  # noqa: BLE001 - handed to the consuming thread by wait_rows/finish
            with self._cond:
                self._error = self._error or exc
                self._cond.notify_all()
            return
        with self._cond:
            self._done[i] = True
            self._cond.notify_all()

    def blocks_of(self, rows: np.ndarray) -> np.ndarray:
        """Used-block indices holding cache rows `rows`."""
        return np.searchsorted(self.cuts, rows, side="right") - 1

    def wait_rows(self, rows: np.ndarray) -> None:
        """Block until cache rows `rows` are written (re-raises a reader's error, e.g. a damaged chunk)."""
        need = np.unique(self.blocks_of(np.asarray(rows, np.int64)))
        if self._pool is None:
            while not self._done[need].all():
                i = int(self.order[self._next])
                self._next += 1
                self._read(i)
                self._done[i] = True
            return
        with self._cond:
            while self._error is None and not self._done[need].all():
                self._cond.wait()
            if self._error is not None:
                raise self._error

    def finish(self) -> RoundCache:
        """Wait for every block, write the offsets and ids, and move the complete cache to `directory`."""
        if self._finished is not None:
            return self._finished
        try:
            self.wait_rows(np.arange(len(self.ids)))
            if self._pool is not None:
                self._pool.shutdown(wait=True)
            self._close()
            self.ptr.tofile(self.tmp / "ptr.bin")
            self.ids.tofile(self.tmp / "ids.bin")
            (self.tmp / "meta.json").write_text(json.dumps({"nodes": self.nodes, "graphs": len(self.ids), "k": self.k}))
            shutil.rmtree(self.directory, ignore_errors=True)
            os.replace(self.tmp, self.directory)  # complete caches only: a crashed build leaves no usable folder
        except BaseException:
            self.abort()
            raise
        self._finished = RoundCache(self.directory)
        return self._finished

    def _close(self) -> None:
        for fd in getattr(self, "_fds", {}).values():
            os.close(fd)
        self._fds = {}

    def abort(self) -> None:
        """Stop reading (queued blocks are dropped, running ones finish) and remove the partial cache."""
        if self._pool is not None:
            with self._cond:
                self._error = self._error or _Aborted()
            self._pool.shutdown(wait=True, cancel_futures=True)
        self._close()
        self.arrays = {}
        self.csr = None
        shutil.rmtree(self.tmp, ignore_errors=True)


class _Aborted(Exception):
    """The build was abandoned (the epoch's consumer stopped early)."""
