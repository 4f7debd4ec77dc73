"""Configuration of the rebalanced sampler and the streaming loader (paper, sub:m5 "Dynamic Data Sampling")."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, kw_only=True)
class LoaderConfig:
    """Every number of the sampler/loader; paper values as defaults, design choices documented per field."""

    resample_every: int = 10  # epochs between redraws of the epoch set (paper: "re-sampled every 10 epochs")
    num_collision: int = 50_000  # collision graphs (score -1) per epoch set (paper: 50,000)
    num_low_quality: int = 50_000  # low-quality graphs (score -0.5) per epoch set (paper: 50,000)
    batch_size: int = 256  # graphs per batch (paper does not state it; design.md measured PyG at 256)
    block_graphs: int = 8192  # graphs per read block, rounded down to whole storage chunks (design.md: read whole chunks)
    shuffle_buffer: int = 32768  # graphs held in memory per shuffle window (bounded memory; a multiple of blocks)
    max_nodes: int = 140  # dense node slots per graph: 70 inside + 70 outside (paper, subsec:m2)
    k: int = 5  # kNN degree, used when inside_only rebuilds the neighbour lists (paper: k = 5)
    inside_only: bool = False  # drop outside nodes and rebuild kNN among inside nodes (ablation "inside points only")
    drop_last: bool = False  # drop the last, short batch of each shard
    prefetch: bool = True  # read the next store block in a background thread while the current one is used
    # readers of the round-cache build: store blocks read, decoded (Blosc), checked (crc32c) and gathered in
    # parallel (all without the GIL); 0 = auto: one per core, at most 8, for a local store; 16 for an object
    # store (concurrent GETs). The cache and the batches do not depend on it.
    read_threads: int = 0
    round_cache: bool = True  # read each redraw round's graphs once into a compact on-disk cache (cache.py)
    cache_dir: str = ""  # parent folder of the round cache ("" = the system temporary folder)
    # check each store array's files against the manifest crc32c the first time they are read (store
    # integrity, docs/store.md); False skips the check (a missing listed file is still an error)
    verify_checksums: bool = True

    def __post_init__(self):
        if int(self.read_threads) < 0:
            raise ValueError(f"LoaderConfig.read_threads must be >= 0 (0 = one per core), got {self.read_threads}")
        for name in ("resample_every", "batch_size", "block_graphs", "shuffle_buffer", "max_nodes", "k"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"LoaderConfig.{name} must be >= 1, got {getattr(self, name)}")
        for name in ("num_collision", "num_low_quality"):
            if int(getattr(self, name)) < 0:
                raise ValueError(f"LoaderConfig.{name} must be >= 0, got {getattr(self, name)}")
