"""torch.distributed for one member over several processes (torchrun): the process group from the launcher's
environment, the rank's device, sums and broadcasts over ranks, and errors raised on every rank at once."""

from __future__ import annotations

import os
from dataclasses import dataclass
from datetime import timedelta

import torch
import torch.distributed as dist

from gtg_data.errors import GtgDataError

BACKENDS = ("auto", "gloo", "nccl")
_LAUNCH_VARS = ("RANK", "WORLD_SIZE", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT")


@dataclass(frozen=True, kw_only=True)
class DistInfo:
    """This process's place in the job: rank, world size, local rank (its device index) and the backend."""

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    backend: str = ""

    @property
    def active(self) -> bool:
        """More than one process trains the member (DistributedDataParallel)."""
        return self.world_size > 1

    @property
    def main(self) -> bool:
        """Rank 0: the only process that writes checkpoints, metrics, plots and ensemble.json."""
        return self.rank == 0


SINGLE = DistInfo()


def launched_world_size() -> int:
    """WORLD_SIZE set by torchrun (1 when not launched by it)."""
    raw = os.environ.get("WORLD_SIZE", "1")
    try:
        return int(raw)
    except ValueError:
        raise GtgDataError(f"environment WORLD_SIZE={raw!r} is not an integer (torchrun sets it)") from None


def current() -> DistInfo:
    """The initialised process group's view (SINGLE when torch.distributed is not initialised)."""
    if not (dist.is_available() and dist.is_initialized()):
        return SINGLE
    return DistInfo(rank=dist.get_rank(), world_size=dist.get_world_size(), local_rank=int(os.environ.get("LOCAL_RANK", dist.get_rank())),
                    backend=str(dist.get_backend()))


def resolve_backend(backend: str, device: str) -> str:
    """"auto" -> nccl when the member trains on CUDA, else gloo."""
    if backend not in BACKENDS:
        raise GtgDataError(f"distributed backend {backend!r} is not one of {BACKENDS}")
    if backend != "auto":
        return backend
    cuda = str(device).startswith("cuda") or (device == "auto" and torch.cuda.is_available())
    return "nccl" if cuda else "gloo"


def init_from_env(*, backend: str = "auto", device: str = "auto", timeout_s: float = 1800.0) -> tuple[DistInfo, bool]:
    """Join the torchrun job described by the environment; (info, whether this call created the group).

    Nothing happens when the group already exists (the caller owns it) or WORLD_SIZE is 1 or unset.
    """
    if dist.is_available() and dist.is_initialized():
        return current(), False
    if launched_world_size() <= 1:
        return SINGLE, False
    if not dist.is_available():
        raise GtgDataError("WORLD_SIZE > 1 but this torch build has no torch.distributed")
    missing = [v for v in _LAUNCH_VARS if v not in os.environ]
    if missing:
        raise GtgDataError(f"WORLD_SIZE={os.environ['WORLD_SIZE']} but {missing} are not set: launch with "
                           "`torchrun --nproc-per-node N -m gtg_data.cli.main train ...`")
    backend = resolve_backend(backend, device)
    if backend == "nccl":
        if not torch.cuda.is_available():
            raise GtgDataError("backend nccl needs CUDA; use --dist-backend gloo on CPU")
        torch.cuda.set_device(int(os.environ["LOCAL_RANK"]))
    dist.init_process_group(backend, timeout=timedelta(seconds=timeout_s))
    return current(), True


def shutdown() -> None:
    """Leave the process group (train_ensemble ends with a barrier, so no rank leaves while rank 0 writes)."""
    if dist.is_available() and dist.is_initialized():
        dist.destroy_process_group()


def rank_device(info: DistInfo, device: str) -> torch.device:
    """The device of this rank: "auto"/"cuda" -> cuda:LOCAL_RANK (CPU without CUDA); "cuda:N" as given."""
    if device == "auto":
        device = "cuda" if torch.cuda.is_available() else "cpu"
    if device == "cuda":
        if not torch.cuda.is_available():
            raise GtgDataError("device 'cuda' requested but CUDA is not available")
        return torch.device("cuda", info.local_rank)
    return torch.device(device)


def _comm_device(info: DistInfo) -> torch.device:
    return torch.device("cuda", torch.cuda.current_device()) if info.backend == "nccl" else torch.device("cpu")


def all_sum(info: DistInfo, values, *, agree: bool = False) -> list[float]:
    """Element-wise sums over ranks (float64). `agree=True` then takes rank 0's result, so every rank holds
    bit-identical numbers whatever the reduction order (used where the numbers decide, e.g. the best epoch)."""
    if not info.active:
        return [float(v) for v in values]
    t = torch.tensor([float(v) for v in values], dtype=torch.float64, device=_comm_device(info))
    dist.all_reduce(t)
    if agree:
        dist.broadcast(t, 0)
    return t.cpu().tolist()


def broadcast(info: DistInfo, obj):
    """Rank 0's picklable `obj` on every rank."""
    if not info.active:
        return obj
    box = [obj if info.main else None]
    dist.broadcast_object_list(box, 0, device=_comm_device(info))
    return box[0]


def barrier(info: DistInfo) -> None:
    if info.active:
        dist.barrier()


def on_main(info: DistInfo, fn, *args, **kw):
    """Run `fn` on rank 0 only; its result on every rank. A GtgDataError there is raised on every rank
    (instead of rank 0 failing while the others wait in the next collective)."""
    if not info.active:
        return fn(*args, **kw)
    out, err = None, None
    if info.main:
        try:
            out = fn(*args, **kw)
        except GtgDataError as exc:
            err = exc
    res, msg = broadcast(info, (out, None if err is None else str(err)))
    if err is not None:
        raise err
    if msg is not None:
        raise GtgDataError(f"rank 0: {msg}")
    return res
