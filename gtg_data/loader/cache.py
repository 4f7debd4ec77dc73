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
from collections import deque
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
        """Read the blocks holding `ids` (sorted) once, in storage order, and write their graphs compactly."""
        from gtg_data.graphs.kernels import gather_graphs_kernel

        directory = Path(directory)
        tmp = directory.with_name(directory.name + f".tmp{os.getpid()}")
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
        blk = np.searchsorted(block_starts, ids, side="right") - 1
        used, cuts = np.unique(blk, return_index=True)
        cuts = np.append(cuts, len(ids))
        fh = {name: open(tmp / f"{name}.bin", "wb") for name in ("xyz", "region", "nbr")}
        counts, nodes = [], 0

        def read(i):  # one store block, decoded, and its selected graphs gathered compactly (both GIL-free)
            b = used[i]
            csr = store.read_rows(int(block_starts[b]), int(block_stops[b]))
            sel = np.ascontiguousarray(ids[cuts[i]:cuts[i + 1]] - int(block_starts[b]), np.int64)
            return gather_graphs_kernel(_plain(csr.node_xyz), _plain(csr.node_region), _plain(csr.nbr),
                                        np.ascontiguousarray(csr.node_ptr, np.int64), sel)

        # blocks are read, decoded and gathered by `threads` background workers, at most threads + 1 blocks
        # ahead, while this thread writes them in order: bounded memory, both cores busy
        threads = max(1, int(threads)) if prefetch and len(used) > 1 else 0
        pool = ThreadPoolExecutor(max_workers=threads) if threads else None
        try:
            ahead = deque(pool.submit(read, i) for i in range(min(threads + 1, len(used)))) if pool else None
            for i in range(len(used)):
                if pool:
                    xyz, region, nbr, cnt = ahead.popleft().result()
                    if i + threads + 1 < len(used):
                        ahead.append(pool.submit(read, i + threads + 1))
                else:
                    xyz, region, nbr, cnt = read(i)
                fh["xyz"].write(np.ascontiguousarray(xyz, np.float32).data)
                fh["region"].write(np.ascontiguousarray(region, np.uint8).data)
                fh["nbr"].write(np.ascontiguousarray(nbr, np.uint8).data)
                counts.append(cnt)
                nodes += len(xyz)
        finally:
            for f in fh.values():
                f.close()
            if pool:
                pool.shutdown(wait=True, cancel_futures=True)
        ptr = np.zeros(len(ids) + 1, np.int64)
        if counts:
            np.cumsum(np.concatenate(counts), out=ptr[1:])
        ptr.tofile(tmp / "ptr.bin")
        np.asarray(ids, np.int64).tofile(tmp / "ids.bin")
        (tmp / "meta.json").write_text(json.dumps({"nodes": nodes, "graphs": len(ids), "k": int(k)}))
        shutil.rmtree(directory, ignore_errors=True)
        os.replace(tmp, directory)  # complete caches only: a crashed build leaves no usable folder
        return cls(directory)
