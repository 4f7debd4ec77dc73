"""One member's training epoch over several ranks with DistributedDataParallel.

Every rank streams its own shard of the epoch (GraphStream shards by rank), so shards can differ by a block
and a rank can run out of batches first. Each step therefore starts with a sum of the ranks' batch sizes:
the step's loss is the MSE over the graphs of all ranks together (each rank's squared errors scaled by
world_size / graphs in the step, which DDP's gradient mean turns into exactly that), and a rank without a
batch takes a zero-weight step on one empty-feature node in eval mode (no BatchNorm statistics change), so
every rank joins every gradient all-reduce and Adam steps identically everywhere. The epoch ends when no
rank has a batch left.

BatchNorm: statistics are per rank (each normalises its own batch of `batch_size` graphs, as a one-process
run with that batch size does; SyncBatchNorm is CUDA-only in torch); running statistics are averaged over
the ranks at the end of each epoch (`sync_buffers`), before validation and the checkpoint.
"""

from __future__ import annotations

import torch
from torch.nn.parallel import DistributedDataParallel

from gtg_data.errors import GtgDataError
from gtg_data.train.distributed import DistInfo, all_sum


def wrap(model: torch.nn.Module, device: torch.device) -> DistributedDataParallel:
    """DDP around `model` (rank 0's weights broadcast to all); buffers are synced by `sync_buffers` instead."""
    ids = [device.index] if device.type == "cuda" else None
    return DistributedDataParallel(model, device_ids=ids, broadcast_buffers=False)


def _idle_batch(model: torch.nn.Module, device: torch.device) -> tuple[torch.Tensor, ...]:
    """One graph of one zero-feature node (its own neighbour): the input of a zero-weight step."""
    cfg = model.config
    return (torch.zeros(1, 1, cfg.in_dim, device=device), torch.zeros(1, 1, 1, dtype=torch.long, device=device),
            torch.ones(1, 1, dtype=torch.bool, device=device))


def train_epoch(ddp: DistributedDataParallel, batches, *, device: torch.device, opt, info: DistInfo) -> tuple[float, int]:
    """One training pass over this rank's shard; (sum of squared errors, graphs) over all ranks."""
    it = iter(batches)
    sse_all, n_all = 0.0, 0
    ddp.train()
    while True:
        b = next(it, None)
        while b is not None and len(b["y"]) < 2:  # BatchNorm cannot train on a single graph (as one process)
            b = next(it, None)
        n_local = 0 if b is None else len(b["y"])
        n_step = int(all_sum(info, [n_local])[0])
        if n_step == 0:
            return sse_all, n_all
        if b is None:
            ddp.eval()
            err2 = ddp(*_idle_batch(ddp.module, device)).sum() * 0.0
            ddp.train()
        else:
            x, nbr, mask = b["x"].to(device, non_blocking=True), b["nbr"].to(device), b["mask"].to(device)
            err2 = (ddp(x, nbr, mask) - b["y"].to(device)).square().sum()
        sse = float(err2.detach())
        bad = b is not None and not torch.isfinite(err2)
        sse_step, n_bad = all_sum(info, [0.0 if bad else sse, int(bad)])
        if n_bad:
            where = f"this rank's batch of graphs {b['ids'][:8].tolist()}..." if bad else "another rank's batch"
            raise GtgDataError(f"rank {info.rank}: non-finite loss on {where}: check the store for non-finite node "
                               "coordinates or targets (`gtg-data info`); training stopped before the weights "
                               "were updated")
        opt.zero_grad(set_to_none=True)
        (err2 * (info.world_size / n_step)).backward()  # DDP averages over ranks: the step's global MSE
        opt.step()
        sse_all += sse_step
        n_all += n_step


def sync_buffers(module: torch.nn.Module, info: DistInfo) -> None:
    """Average the float buffers (BatchNorm running mean/var) over the ranks; integer ones from rank 0."""
    import torch.distributed as dist

    for buf in module.buffers():
        if buf.is_floating_point():
            dist.all_reduce(buf)
            buf.div_(info.world_size)
        else:
            dist.broadcast(buf, 0)
