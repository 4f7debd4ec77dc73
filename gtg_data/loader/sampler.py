"""Rebalanced epoch sets and their block-shuffled, storage-ordered read plan (paper, sub:m5).

Every `resample_every` epochs the epoch set is redrawn: all feasible graphs (score >= 0), up to
`num_collision` collision graphs and up to `num_low_quality` low-quality graphs. The order in which an
epoch visits its graphs is a pure function of (seed, epoch): chunk-aligned blocks of the store are shuffled,
consecutive shuffled blocks form windows of at most `shuffle_buffer` rows, and the selected graphs of a
window are permuted in memory. Only the per-graph class and scene columns are touched, never node data.
"""

from __future__ import annotations

import logging
import warnings
from dataclasses import dataclass

import numpy as np

from gtg_data.label_classes import CLASS_COLLISION, CLASS_FEASIBLE, CLASS_LOW_QUALITY
from gtg_data.loader.config import LoaderConfig

log = logging.getLogger(__name__)

_SALT_DRAW = 0x5E7  # separates the random streams of set draws and epoch orders
_SALT_ORDER = 0x0BD


class FewerGraphsWarning(UserWarning):
    """A class holds fewer graphs than an epoch set asks for: every one of them is taken."""


@dataclass(frozen=True, kw_only=True)
class EpochPlan:
    """Read plan of one epoch: windows of blocks, and the graph ids of each window in emission order."""

    epoch: int
    block_starts: np.ndarray  # (nb,) int64 first global row of every block of the store
    block_stops: np.ndarray  # (nb,) int64
    window_blocks: list  # per window: int64 array of block indices, in storage (ascending) order
    window_ids: list  # per window: int64 array of global graph ids in emission order

    @property
    def order(self) -> np.ndarray:
        """All graph ids of the epoch in emission order (single shard)."""
        return np.concatenate(self.window_ids) if self.window_ids else np.zeros(0, dtype=np.int64)


def store_blocks(store, block_graphs: int) -> tuple[np.ndarray, np.ndarray]:
    """Chunk-aligned read blocks (start, stop) of global rows, never crossing a unit boundary."""
    cg = max(1, int(store.chunk_graphs or 1))
    bg = max(cg, (int(block_graphs) // cg) * cg)
    units = list(store.units)
    if not units:
        n = int(store.num_graphs)
        units_arr = np.array([[0, n]], dtype=np.int64)
    else:
        units_arr = np.array([[u.row_start, u.num_graphs] for u in units], dtype=np.int64)
        units_arr = units_arr[units_arr[:, 1] > 0]
    nblk = -(-units_arr[:, 1] // bg)
    uidx = np.repeat(np.arange(len(units_arr)), nblk)
    k = np.arange(int(nblk.sum()), dtype=np.int64) - np.repeat(np.cumsum(nblk) - nblk, nblk)
    starts = units_arr[uidx, 0] + k * bg
    stops = np.minimum(starts + bg, units_arr[uidx, 0] + units_arr[uidx, 1])
    order = np.argsort(starts, kind="stable")
    return starts[order], stops[order]


class RebalancedSampler:
    """Per-epoch rebalanced graph ids and their streaming read plan; a pure function of (seed, epoch).

    Holds one byte per graph (the class column) plus class counts per bucket of POOL_BUCKET graphs.
    """

    POOL_BUCKET = 1 << 20  # graphs per bucket of the rank -> id mapping of a redraw

    def __init__(self, cls: np.ndarray, block_starts: np.ndarray, block_stops: np.ndarray, *,
                 config: LoaderConfig | None = None, seed: int = 0, scene: np.ndarray | None = None,
                 scenes=None, name: str = "store", require_feasible: bool = True):
        self.config = config or LoaderConfig()
        self.seed = int(seed)
        self.name = name
        cls = np.asarray(cls)
        self.num_graphs = len(cls)
        self.block_starts = np.asarray(block_starts, dtype=np.int64)
        self.block_stops = np.asarray(block_stops, dtype=np.int64)
        self.scenes = None
        if scenes is not None:
            if scene is None:
                raise ValueError(f"{name}: a scene filter needs the per-graph 'scene' column")
            self.scenes = sorted({int(s) for s in scenes})
            eligible = np.isin(np.asarray(scene), self.scenes)
            if not eligible.any():
                present = np.unique(np.asarray(scene))
                raise ValueError(f"{name}: scene filter {self.scenes} matches no graph; scenes present: "
                                 f"{present[:20].tolist()}{' ...' if len(present) > 20 else ''}")
            cls = np.where(eligible, cls, -1).astype(np.int8)  # filtered-out graphs join no pool
        # the pools are not held as id arrays (8 bytes per graph): only the class column (1 byte per graph)
        # and per-bucket class counts; a redraw maps drawn ranks to ids bucket by bucket (_pool_ids)
        self._cls = np.asarray(cls, dtype=np.int8) if cls.dtype.kind in "iub" else np.asarray(cls)
        self._bucket = int(self.POOL_BUCKET)
        nb = -(-len(cls) // self._bucket)
        self._bucket_counts = {c: np.zeros(nb, np.int64) for c in (CLASS_FEASIBLE, CLASS_COLLISION, CLASS_LOW_QUALITY)}
        for b in range(nb):
            chunk = self._cls[b * self._bucket:(b + 1) * self._bucket]
            counts = np.bincount(chunk[chunk >= 0].astype(np.int64), minlength=3)
            for c in self._bucket_counts:
                self._bucket_counts[c][b] = counts[c] if c < len(counts) else 0
        self._counts = {c: int(v.sum()) for c, v in self._bucket_counts.items()}
        if require_feasible and self._counts[CLASS_FEASIBLE] == 0:
            raise ValueError(f"{name}: no feasible graph (score >= 0)"
                             + (f" in scenes {self.scenes}" if self.scenes is not None else "")
                             + "; the model cannot be trained on negatives only")
        self._warned = False

    @classmethod
    def from_store(cls, store, *, config: LoaderConfig | None = None, seed: int = 0, scenes=None,
                   require_feasible: bool = True) -> RebalancedSampler:
        """Sampler over a Store (zarr or in-memory): reads only the 'cls' and (with a filter) 'scene' columns.

        `require_feasible=False` allows a set without feasible graphs (validation folds).
        """
        config = config or LoaderConfig()
        starts, stops = store_blocks(store, config.block_graphs)
        scene = store.column("scene") if scenes is not None else None
        name = str(store.url)
        return cls(store.column("cls"), starts, stops, config=config, seed=seed, scene=scene, scenes=scenes, name=name,
                   require_feasible=require_feasible)

    def round_of(self, epoch: int) -> int:
        """Index of the redraw that epoch `epoch` uses (a new set every `resample_every` epochs)."""
        return int(epoch) // self.config.resample_every

    def class_counts(self) -> dict[int, int]:
        """Available graphs per class (after the scene filter)."""
        return dict(self._counts)

    def _pool_ids(self, c: int, ranks: np.ndarray | None = None) -> np.ndarray:
        """Global ids of class c in ascending order (all, or those of the given ranks among them, in rank order);
        equal to np.flatnonzero(cls == c)[ranks] without holding that array."""
        if ranks is None:
            return np.flatnonzero(self._cls == c).astype(np.int64)
        ranks = np.asarray(ranks, np.int64)
        ends = np.cumsum(self._bucket_counts[c])
        bucket = np.searchsorted(ends, ranks, side="right")
        out = np.empty(len(ranks), np.int64)
        for b in np.unique(bucket):
            sel = np.flatnonzero(bucket == b)
            lo = b * self._bucket
            ids = np.flatnonzero(self._cls[lo:lo + self._bucket] == c) + lo
            out[sel] = ids[ranks[sel] - (ends[b] - self._bucket_counts[c][b])]
        return out

    def epoch_set(self, epoch: int) -> np.ndarray:
        """Sorted global ids of the epoch set of `epoch` (equal for all epochs of one redraw round)."""
        rnd = self.round_of(epoch)
        rng = np.random.default_rng([self.seed, _SALT_DRAW, rnd])
        parts = [self._pool_ids(CLASS_FEASIBLE)]
        for c, want, label in ((CLASS_COLLISION, self.config.num_collision, "collision"),
                               (CLASS_LOW_QUALITY, self.config.num_low_quality, "low-quality")):
            n = self._counts[c]
            if n <= want:
                if n < want and not self._warned:
                    warnings.warn(f"{self.name}: only {n} {label} graphs, fewer than the {want} asked; "
                                  "taking all of them", FewerGraphsWarning, stacklevel=2)
                parts.append(self._pool_ids(c))
            else:  # rng.choice(pool, k) draws the same positions as rng.choice(len(pool), k): same sets as before
                parts.append(self._pool_ids(c, rng.choice(n, size=want, replace=False)))
        self._warned = True
        return np.sort(np.concatenate(parts))

    def plan(self, epoch: int) -> EpochPlan:
        """The read plan of `epoch`: shuffled chunk-aligned blocks grouped into windows, ids permuted per window."""
        ids = self.epoch_set(epoch)
        rng = np.random.default_rng([self.seed, _SALT_ORDER, int(epoch)])
        blk = np.searchsorted(self.block_starts, ids, side="right") - 1
        used = np.unique(blk)
        perm = rng.permutation(len(used))
        sizes = self.block_stops[used] - self.block_starts[used]
        # windows: consecutive shuffled blocks while their rows fit in the shuffle buffer
        shuffled_sizes = sizes[perm]
        cap = max(int(self.config.shuffle_buffer), int(shuffled_sizes.max(initial=1)))
        win_of_shuffled = np.zeros(len(used), dtype=np.int64)
        if len(used):
            # greedy packing is a running sum reset at each overflow; vectorise by packing on cumulative rows
            csum = np.cumsum(shuffled_sizes)
            win_of_shuffled = (csum - 1) // cap
            # a block straddling a window boundary opens the next window (so windows never exceed cap rows
            # by more than one block); keep indices contiguous
            _, win_of_shuffled = np.unique(win_of_shuffled, return_inverse=True)
        rank_of_used = np.empty(len(used), dtype=np.int64)
        rank_of_used[perm] = np.arange(len(used))
        win_of_used = win_of_shuffled[rank_of_used]
        pos = np.searchsorted(used, blk)
        win = win_of_used[pos]
        key = rng.random(len(ids))
        order = np.lexsort((key, win))
        ids_o, win_o = ids[order], win[order]
        nwin = int(win_of_shuffled.max()) + 1 if len(used) else 0
        cuts = np.searchsorted(win_o, np.arange(nwin + 1))
        window_ids = [ids_o[cuts[w]:cuts[w + 1]] for w in range(nwin)]
        wb_order = np.lexsort((used, win_of_used))
        bcuts = np.searchsorted(win_of_used[wb_order], np.arange(nwin + 1))
        window_blocks = [used[wb_order[bcuts[w]:bcuts[w + 1]]] for w in range(nwin)]
        return EpochPlan(epoch=int(epoch), block_starts=self.block_starts, block_stops=self.block_stops, window_blocks=window_blocks, window_ids=window_ids)

    def order(self, epoch: int) -> np.ndarray:
        """All ids of `epoch` in emission order (one shard)."""
        return self.plan(epoch).order

    def state_dict(self) -> dict:
        """The sampler's identity; its epoch sets and orders follow from it (and the store)."""
        return {"seed": self.seed, "config": {k: getattr(self.config, k) for k in
                                              ("resample_every", "num_collision", "num_low_quality",
                                               "block_graphs", "shuffle_buffer")},
                "scenes": self.scenes, "num_graphs": self.num_graphs}

    def load_state_dict(self, state: dict) -> None:
        """Restore the seed; refuse a state from another store, filter or sampling configuration."""
        if state.get("num_graphs") != self.num_graphs:
            raise ValueError(f"sampler state is for a store of {state.get('num_graphs')} graphs, "
                             f"this one has {self.num_graphs}")
        if state.get("scenes") != self.scenes:
            raise ValueError(f"sampler state has scene filter {state.get('scenes')}, this sampler {self.scenes}")
        mine = self.state_dict()["config"]
        if state.get("config") != mine:
            raise ValueError(f"sampler state config {state.get('config')} differs from {mine}")
        self.seed = int(state["seed"])
