"""GraphStream: a torch IterableDataset that streams rebalanced dense batches from a graph store.

Default (round_cache): once per redraw round each (rank, worker) shard reads its store blocks (chunk-aligned,
dealt round-robin) whole and in storage order, keeps the selected graphs in a compact memory-mapped cache
(loader/cache.py), and every epoch streams that cache in shuffled blocks with a bounded in-memory shuffle.
Without the cache, the sampler's per-epoch plan is streamed straight from the store (windows of shuffled
blocks dealt round-robin to the shards). Either way every graph of an epoch is delivered exactly once across
all ranks and DataLoader workers, and memory is bounded by about two windows of CSR plus a batch.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import weakref
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import torch

from gtg_data.formats import LOADER_STATE
from gtg_data.graphs.csr import CSRGraphs, dense_rows, densify
from gtg_data.loader.cache import RoundCache, RoundCacheBuild, auto_read_threads, window_rows
from gtg_data.loader.config import LoaderConfig
from gtg_data.loader.sampler import RebalancedSampler

STATE_VERSION = LOADER_STATE.version  # gtg_data/formats.py
_SALT_CACHE_ORDER = 0xCAC


def _dist_rank_world() -> tuple[int, int]:
    if torch.distributed.is_available() and torch.distributed.is_initialized():
        return torch.distributed.get_rank(), torch.distributed.get_world_size()
    return 0, 1


def to_torch(batch: dict[str, np.ndarray]) -> dict[str, torch.Tensor]:
    """numpy batch -> torch tensors (shared memory, no copy)."""
    return {k: torch.from_numpy(np.ascontiguousarray(v)) for k, v in batch.items()}


class GraphStream(torch.utils.data.IterableDataset):
    """Dense rebalanced batches {x (B,140,5), nbr (B,140,k), mask (B,140), y (B,), ids (B,)} of one epoch.

    Call `set_epoch(e)` before iterating each epoch (as with DistributedSampler). `state_dict()` records
    the epoch and the graphs already delivered by this (single-process) stream, for exact mid-epoch resume
    with num_workers=0; under DataLoader workers resume at epoch boundaries.
    """

    def __init__(self, store, *, sampler: RebalancedSampler | None = None, config: LoaderConfig | None = None,
                 seed: int = 0, scenes=None, rank: int | None = None, world_size: int | None = None,
                 target: str = "score"):
        super().__init__()
        self.store = store
        self.config = config or (sampler.config if sampler is not None else LoaderConfig())
        self.sampler = sampler or RebalancedSampler.from_store(store, config=self.config, seed=seed, scenes=scenes)
        self._rank, self._world = rank, world_size
        if (rank is None) != (world_size is None):
            raise ValueError("give both rank and world_size, or neither")
        if world_size is not None and not 0 <= rank < world_size:
            raise ValueError(f"rank {rank} outside [0, world_size={world_size})")
        self.target = target
        if hasattr(store, "verify"):  # the store checks each array's checksums on first read unless opted out
            store.verify = bool(self.config.verify_checksums)
        self._y = np.asarray(store.column(target), dtype=np.float32)
        self.epoch = 0
        self._offset = 0  # graphs of this epoch already delivered (resume point)
        self._delivered = 0
        self._cache, self._cache_key = None, None
        self._k = int(store.meta.graph.get("k", self.config.k))
        self._cache_root = None
        _load_kernels(self._k)
        if self.config.round_cache:
            base = Path(self.config.cache_dir) if self.config.cache_dir else Path(tempfile.gettempdir())
            base.mkdir(parents=True, exist_ok=True)
            self._cache_root = Path(tempfile.mkdtemp(prefix="gtg-loader-", dir=base))
            weakref.finalize(self, _remove_cache, self._cache_root, os.getpid())

    # -- epoch / state ---------------------------------------------------------------------------------
    def set_epoch(self, epoch: int) -> None:
        """Select the epoch to stream next (resets the mid-epoch position)."""
        self.epoch = int(epoch)
        self._offset = 0
        self._delivered = 0

    def state_dict(self) -> dict:
        """Exact position: epoch, graphs delivered in it, and the sampler identity."""
        return {"version": STATE_VERSION, "epoch": self.epoch, "offset": self._offset + self._delivered,
                "sampler": self.sampler.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        """Resume at the recorded position (the next iteration skips the graphs already delivered)."""
        if state.get("version") != STATE_VERSION:
            raise ValueError(f"loader state version {state.get('version')} is not {STATE_VERSION}")
        self.sampler.load_state_dict(state["sampler"])
        self.epoch = int(state["epoch"])
        self._offset = int(state["offset"])
        self._delivered = 0

    # -- sharding --------------------------------------------------------------------------------------
    def shard(self) -> tuple[int, int]:
        """(index, count) of the shard this process/worker streams."""
        if self._world is not None:
            rank, world = self._rank, self._world
        else:
            rank, world = _dist_rank_world()
        info = torch.utils.data.get_worker_info()
        wid, nw = (info.id, info.num_workers) if info is not None else (0, 1)
        return rank * nw + wid, world * nw

    def shard_windows(self, epoch: int | None = None):
        """(blocks, ids) windows of this shard for `epoch`."""
        plan = self.sampler.plan(self.epoch if epoch is None else epoch)
        s, n = self.shard()
        return [(plan.window_blocks[w], plan.window_ids[w]) for w in range(s, len(plan.window_ids), n)], plan

    def num_graphs(self, epoch: int | None = None) -> int:
        """Graphs this shard delivers in `epoch`."""
        return len(self.epoch_order(epoch))

    # -- reading ---------------------------------------------------------------------------------------
    def _read_window(self, blocks: np.ndarray, ids: np.ndarray, plan):
        """CSR of the graphs `ids` (in that order), reading each block of the window once, whole."""
        parts = [self.store.read_rows(int(plan.block_starts[b]), int(plan.block_stops[b])) for b in blocks]
        raw = CSRGraphs.concat(parts)
        starts = plan.block_starts[blocks]
        sizes = plan.block_stops[blocks] - starts
        offs = np.cumsum(sizes) - sizes  # first row of each block inside `raw`
        which = np.searchsorted(starts, ids, side="right") - 1
        return raw.take(offs[which] + (ids - starts[which]))

    def _make_batch(self, csr, ids: np.ndarray) -> dict[str, torch.Tensor]:
        d = densify(csr, max_nodes=self.config.max_nodes, inside_only=self.config.inside_only, k=self.config.k)
        d["y"] = self._y[ids]
        d["ids"] = ids.astype(np.int64)
        return to_torch(d)

    def _todo(self, wins, plan):
        """Windows still to stream (after the resume offset), each with only the blocks it still needs."""
        skip, todo = self._offset, []
        for blocks, ids in wins:
            if skip >= len(ids):
                skip -= len(ids)
                continue
            ids = ids[skip:]
            skip = 0
            blocks = blocks[np.isin(blocks, np.searchsorted(plan.block_starts, ids, side="right") - 1)]
            todo.append((blocks, ids))
        return todo

    # -- round cache -----------------------------------------------------------------------------------
    def _shard_ids(self, epoch: int) -> np.ndarray:
        """Sorted ids of this shard in the round of `epoch`: the store blocks holding the set, dealt round-robin."""
        s, n = self.shard()
        ids = self.sampler.epoch_set(epoch)
        blk = np.searchsorted(self.sampler.block_starts, ids, side="right") - 1
        used = np.unique(blk)
        return ids[np.isin(blk, used[s::n])]

    def _cache_windows(self, epoch: int, n_rows: int) -> list[np.ndarray]:
        s, n = self.shard()
        rng = np.random.default_rng([self.sampler.seed, _SALT_CACHE_ORDER, int(epoch), s, n])
        return window_rows(n_rows, self.config.block_graphs, self.config.shuffle_buffer, rng)

    def _round_cache(self, epoch: int, *, building: bool = False):
        """This shard's cache of the round of `epoch`, built now when absent. building=True: when it must be
        built, return the RoundCacheBuild in progress instead (reading its blocks in the order `epoch`
        delivers their graphs), for the caller to consume while it builds and `finish`."""
        s, n = self.shard()
        rnd = self.sampler.round_of(epoch)
        key = (rnd, s, n, self.sampler.seed)
        if self._cache is not None and self._cache_key == key:
            return self._cache
        ids = self._shard_ids(epoch)
        d = self._cache_root / f"seed{self.sampler.seed}_r{rnd}_s{s}of{n}"
        cache = None
        if (d / "meta.json").is_file():  # built by an earlier worker process of this stream
            try:
                cache = RoundCache(d)
                if not np.array_equal(cache.ids, ids):
                    cache = None
            except (OSError, ValueError, KeyError):
                cache = None
        if cache is None:
            for old in self._cache_root.glob(f"seed*_r*_s{s}of{n}"):
                if old != d:
                    shutil.rmtree(old, ignore_errors=True)
            threads = (self.config.read_threads or auto_read_threads(self.store)) if self.config.prefetch else 0
            rows = np.concatenate(self._cache_windows(epoch, len(ids)) or [np.zeros(0, np.int64)]) if building else None
            build = RoundCacheBuild(self.store, ids, block_starts=self.sampler.block_starts,
                                    block_stops=self.sampler.block_stops, directory=d, k=self._k, threads=threads,
                                    row_order=rows)
            if building:
                build.key = key
                return build
            cache = build.finish()
        self._cache, self._cache_key = cache, key
        return cache

    def epoch_order(self, epoch: int | None = None) -> np.ndarray:
        """Graph ids in the order this shard delivers them in `epoch` (computed without reading node data)."""
        epoch = self.epoch if epoch is None else epoch
        if self.config.round_cache:
            ids = self._shard_ids(epoch)
            wins = self._cache_windows(epoch, len(ids))
            return ids[np.concatenate(wins)] if wins else np.zeros(0, np.int64)
        wins, _ = self.shard_windows(epoch)
        return np.concatenate([w for _, w in wins]) if wins else np.zeros(0, np.int64)

    # -- iteration -------------------------------------------------------------------------------------
    def _windows(self):
        """(csr, ids) of every window still to deliver this epoch, in order."""
        if self.config.round_cache:
            cache = self._round_cache(self.epoch)
            skip = self._offset
            for rows in self._cache_windows(self.epoch, len(cache.ids)):
                if skip >= len(rows):
                    skip -= len(rows)
                    continue
                rows, skip = rows[skip:], 0
                yield cache.csr.take(rows), cache.ids[rows]
            return
        wins, plan = self.shard_windows()
        todo = self._todo(wins, plan)
        # the next window is read in a background thread (zarr decodes without the GIL) while this one is
        # densified: at most two windows in memory
        pool = ThreadPoolExecutor(max_workers=1) if self.config.prefetch and len(todo) > 1 else None
        try:
            nxt = None
            for w, (blocks, ids) in enumerate(todo):
                csr = nxt.result() if nxt is not None else self._read_window(blocks, ids, plan)
                nxt = pool.submit(self._read_window, *todo[w + 1], plan) if pool and w + 1 < len(todo) else None
                yield csr, ids
        finally:
            if pool is not None:
                pool.shutdown(wait=True, cancel_futures=True)

    def _cached_batches(self):
        """The epoch's batches gathered straight from the round cache: each batch is one compiled pass from
        the cache's memory-mapped node arrays into the dense batch (no intermediate CSR copy of a window).
        Batches are consecutive runs of the epoch order (the windows concatenated), as in the general path.
        When the round's cache is still to be built, its readers run in the background and each batch waits
        only for the store blocks holding its graphs; an epoch left early drops the partial cache."""
        cache = self._round_cache(self.epoch, building=True)
        build = cache if isinstance(cache, RoundCacheBuild) else None
        try:
            wins = self._cache_windows(self.epoch, len(cache.ids))
            order = np.concatenate(wins)[self._offset:] if wins else np.zeros(0, np.int64)
            csr, bs = cache.csr, self.config.batch_size
            ptr = csr.node_ptr
            for a in range(0, len(order), bs):
                rows = order[a:a + bs]
                if len(rows) < bs and self.config.drop_last:
                    break
                if build is not None:
                    build.wait_rows(rows)
                first = ptr[rows]
                d = dense_rows(csr.node_xyz, csr.node_region, csr.nbr, first, ptr[rows + 1] - first,
                               max_nodes=self.config.max_nodes, k=csr.k)
                ids = cache.ids[rows]
                d["y"] = self._y[ids]
                d["ids"] = ids
                self._delivered += len(rows)
                yield to_torch(d)
            if build is not None:
                self._cache, self._cache_key = build.finish(), build.key
                build = None
        finally:
            if build is not None:
                build.abort()

    def __iter__(self):
        if self.config.round_cache and not self.config.inside_only:
            yield from self._cached_batches()
            return
        bs = self.config.batch_size
        carry_csr, carry_ids = None, np.zeros(0, np.int64)
        for csr, ids in self._windows():
            if carry_csr is not None:
                csr = CSRGraphs.concat([carry_csr, csr])
                ids = np.concatenate([carry_ids, ids])
            nfull = len(ids) // bs
            for i in range(nfull):
                batch = self._make_batch(csr.slice(i * bs, (i + 1) * bs), ids[i * bs:(i + 1) * bs])
                self._delivered += bs
                yield batch
            rest = np.arange(nfull * bs, len(ids))
            carry_csr, carry_ids = (csr.take(rest), ids[rest]) if len(rest) else (None, np.zeros(0, np.int64))
        if carry_csr is not None and len(carry_ids) and not self.config.drop_last:
            batch = self._make_batch(carry_csr, carry_ids)
            self._delivered += len(carry_ids)
            yield batch


def _load_kernels(k: int) -> None:
    """Load the batch path's compiled kernels (numba's on-disk cache; a one-off compile on a new machine) now,
    at construction, for the argument types the epochs use: the store's arrays (writable) in the round-cache
    build, the cache's read-only memory maps in the batches."""
    from gtg_data.loader.kernels import gather_into_kernel

    xyz, region, nbr, ptr = np.zeros((1, 3), np.float32), np.zeros(1, np.uint8), np.zeros((1, k), np.uint8), \
        np.array([0, 1], np.int64)
    gather_into_kernel(xyz, region, nbr, ptr, np.zeros(1, np.int64), xyz.copy(), region.copy(), nbr.copy())
    dense_rows(xyz, region, nbr, ptr[:1], ptr[1:], max_nodes=1, k=k)
    for a in (xyz, region, nbr):
        a.flags.writeable = False
    dense_rows(xyz, region, nbr, ptr[:1], ptr[1:], max_nodes=1, k=k)


def _remove_cache(root: Path, owner: int) -> None:
    if os.getpid() == owner:  # forked DataLoader workers never delete the owner's cache
        shutil.rmtree(root, ignore_errors=True)


def dense_batches(csr, *, batch_size: int = 1024, max_nodes: int = 140, inside_only: bool = False, k: int = 5):
    """Dense torch batches of all graphs of a CSR block, in order (inference; no sampling)."""
    n = len(csr.node_ptr) - 1
    for a in range(0, n, batch_size):
        yield to_torch(densify(csr.slice(a, a + batch_size), max_nodes=max_nodes, inside_only=inside_only, k=k))


def to_pyg_batch(batch: dict):
    """A dense batch as a torch_geometric Batch (x (M,5), edge_index neighbour->node, y, batch); PyG is optional."""
    try:
        from torch_geometric.data import Batch
    except ImportError as exc:  # pragma: no cover - PyG is a dev extra
        raise ImportError("to_pyg_batch needs torch_geometric (pip install gtg-data[dev])") from exc
    x, nbr, mask = batch["x"], batch["nbr"], batch["mask"]
    b, n, k = nbr.shape
    counts = mask.sum(1)
    flat_mask = mask.reshape(-1)
    # real nodes are the first `count` slots of each graph; new global index of slot (g, i)
    offs = torch.cumsum(counts, 0) - counts
    node_x = x.reshape(-1, x.shape[-1])[flat_mask]
    gidx = torch.repeat_interleave(torch.arange(b), counts)
    local = torch.arange(int(counts.sum())) - torch.repeat_interleave(offs, counts)
    src = nbr.reshape(b * n, k)[flat_mask].long() + torch.repeat_interleave(offs, counts)[:, None]
    dst = (local + torch.repeat_interleave(offs, counts))[:, None].expand(-1, k)
    edge_index = torch.stack([src.reshape(-1), dst.reshape(-1)])
    out = Batch(x=node_x, edge_index=edge_index, batch=gidx, ptr=torch.cat([torch.zeros(1, dtype=torch.long),
                                                                             torch.cumsum(counts, 0)]))
    if "y" in batch:
        out.y = batch["y"]
    out._num_graphs = b
    return out
