"""Run a function on several torch.distributed ranks in spawned processes (tests; gloo on CPU).

`run_ranks(fn, 2, *args)` starts 2 processes that join one process group (a free local port) with the
torchrun environment variables set, call fn(*args) on each, and returns the ranks' results in rank order.
fn must be importable (a module-level function) and its result picklable.
"""

from __future__ import annotations

import os
import pickle
import socket
import tempfile
from pathlib import Path


def free_port() -> int:
    """A TCP port free on localhost right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _rank_main(rank: int, fn, world_size: int, port: int, backend: str, threads: int, out: str, args) -> None:
    import torch
    import torch.distributed as dist

    os.environ.update({"RANK": str(rank), "WORLD_SIZE": str(world_size), "LOCAL_RANK": str(rank),
                       "LOCAL_WORLD_SIZE": str(world_size), "MASTER_ADDR": "127.0.0.1", "MASTER_PORT": str(port)})
    torch.set_num_threads(threads)
    dist.init_process_group(backend, rank=rank, world_size=world_size)
    try:
        result = fn(*args)
        dist.barrier()
    finally:
        dist.destroy_process_group()
    with open(Path(out) / f"rank{rank}.pkl", "wb") as fh:
        pickle.dump(result, fh)


def run_ranks(fn, world_size: int, *args, backend: str = "gloo", threads: int = 1) -> list:
    """fn(*args) on `world_size` spawned ranks of one process group; their results in rank order."""
    import torch.multiprocessing as mp

    with tempfile.TemporaryDirectory(prefix="gtg-ranks-") as out:
        mp.start_processes(_rank_main, args=(fn, world_size, free_port(), backend, threads, out, args),
                           nprocs=world_size, join=True, start_method="spawn")
        results = []
        for r in range(world_size):
            with open(Path(out) / f"rank{r}.pkl", "rb") as fh:
                results.append(pickle.load(fh))
    return results
