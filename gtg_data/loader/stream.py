"""GraphStream: a torch IterableDataset that streams rebalanced dense batches from a graph store.

Reads follow the sampler's plan: each window's chunk-aligned blocks are read whole (in ascending storage
order) with Store.read_rows, only the selected graphs are kept (CSR), and batches are densified from the
in-memory permutation. Memory is bounded by one window (about `shuffle_buffer` rows of CSR) plus a batch.
Windows are dealt round-robin to the (rank, worker) shards, so every graph of an epoch is delivered exactly
once across all ranks and DataLoader workers.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np
import torch

from gtg_data.loader.config import LoaderConfig
from gtg_data.loader.csr import concat_blocks, densify, slice_graphs, take_graphs
from gtg_data.loader.sampler import RebalancedSampler

STATE_VERSION = 1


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

    def __init__(self, store, sampler: RebalancedSampler | None = None, config: LoaderConfig | None = None,
                 seed: int = 0, scenes=None, rank: int | None = None, world_size: int | None = None,
                 target: str = "score"):
        super().__init__()
        self.store = store
        self.config = config or (sampler.config if sampler is not None else LoaderConfig())
        self.sampler = sampler or RebalancedSampler.from_store(store, self.config, seed=seed, scenes=scenes)
        self._rank, self._world = rank, world_size
        if (rank is None) != (world_size is None):
            raise ValueError("give both rank and world_size, or neither")
        if world_size is not None and not 0 <= rank < world_size:
            raise ValueError(f"rank {rank} outside [0, world_size={world_size})")
        self.target = target
        self._y = np.asarray(store.column(target), dtype=np.float32)
        self.epoch = 0
        self._offset = 0  # graphs of this epoch already delivered (resume point)
        self._delivered = 0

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
        wins, _ = self.shard_windows(epoch)
        return int(sum(len(ids) for _, ids in wins))

    # -- reading ---------------------------------------------------------------------------------------
    def _read_window(self, blocks: np.ndarray, ids: np.ndarray, plan):
        """CSR of the graphs `ids` (in that order), reading each block of the window once, whole."""
        parts = [self.store.read_rows(int(plan.block_starts[b]), int(plan.block_stops[b])) for b in blocks]
        raw = parts[0] if len(parts) == 1 else concat_blocks(parts)
        starts = plan.block_starts[blocks]
        sizes = plan.block_stops[blocks] - starts
        offs = np.cumsum(sizes) - sizes  # first row of each block inside `raw`
        which = np.searchsorted(starts, ids, side="right") - 1
        return take_graphs(raw, offs[which] + (ids - starts[which]))

    def _make_batch(self, csr, ids: np.ndarray) -> dict[str, torch.Tensor]:
        d = densify(csr, self.config.max_nodes, inside_only=self.config.inside_only, k=self.config.k)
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

    def __iter__(self):
        wins, plan = self.shard_windows()
        todo = self._todo(wins, plan)
        bs = self.config.batch_size
        carry_csr, carry_ids = None, np.zeros(0, np.int64)
        # the next window is read in a background thread (zarr decodes without the GIL) while this one is
        # densified: at most two windows in memory
        pool = ThreadPoolExecutor(max_workers=1) if self.config.prefetch and len(todo) > 1 else None
        try:
            nxt = None
            for w, (blocks, ids) in enumerate(todo):
                if nxt is not None:
                    csr = nxt.result()
                else:
                    csr = self._read_window(blocks, ids, plan)
                nxt = pool.submit(self._read_window, *todo[w + 1], plan) if pool and w + 1 < len(todo) else None
                if carry_csr is not None:
                    csr = concat_blocks([carry_csr, csr])
                    ids = np.concatenate([carry_ids, ids])
                nfull = len(ids) // bs
                for i in range(nfull):
                    batch = self._make_batch(slice_graphs(csr, i * bs, (i + 1) * bs), ids[i * bs:(i + 1) * bs])
                    self._delivered += bs
                    yield batch
                rest = np.arange(nfull * bs, len(ids))
                carry_csr, carry_ids = (take_graphs(csr, rest), ids[rest]) if len(rest) else (None, np.zeros(0, np.int64))
        finally:
            if pool is not None:
                pool.shutdown(wait=True, cancel_futures=True)
        if carry_csr is not None and len(carry_ids) and not self.config.drop_last:
            batch = self._make_batch(carry_csr, carry_ids)
            self._delivered += len(carry_ids)
            yield batch


def dense_batches(csr, batch_size: int = 1024, max_nodes: int = 140, inside_only: bool = False, k: int = 5):
    """Dense torch batches of all graphs of a CSR block, in order (inference; no sampling)."""
    n = len(csr.node_ptr) - 1
    for a in range(0, n, batch_size):
        yield to_torch(densify(slice_graphs(csr, a, min(n, a + batch_size)), max_nodes, inside_only=inside_only, k=k))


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
