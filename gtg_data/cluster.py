"""Dask client of gtg_data.fanout.run_units (every verb that works unit by unit): a process-based LocalCluster, or
an existing scheduler by address."""

from __future__ import annotations

import logging
import os
from contextlib import contextmanager

import dask

from gtg_data.errors import GtgDataError

log = logging.getLogger(__name__)


def scheduler_address(explicit: str | None) -> str | None:
    """The scheduler to use: the explicit address, else $DASK_SCHEDULER_ADDRESS, else None (LocalCluster)."""
    return explicit or os.environ.get("DASK_SCHEDULER_ADDRESS") or None


def _quiet_distributed_logs():
    """Lower distributed's client-side chatter (start/stop INFO lines) to errors; returns the undo function."""
    logger = logging.getLogger("distributed")
    old = logger.level
    if not log.isEnabledFor(logging.DEBUG):
        logger.setLevel(logging.ERROR)
    return lambda: logger.setLevel(old)


_DASK_MALLOC_TRIM = 65536  # distributed's default MALLOC_TRIM_THRESHOLD_ for the processes its nannies spawn


def worker_environ() -> dict:
    """The environment LocalCluster workers start with: distributed's `nanny.pre-spawn-environ` (its BLAS and
    OpenMP pools on one thread: one process per core) less its default ``MALLOC_TRIM_THRESHOLD_=65536``.

    Setting any malloc threshold turns off glibc's dynamic mmap threshold, so every allocation above 128 KiB
    (each NumPy temporary of a unit) becomes a fresh mmap, page-faulted and unmapped again: about 20 % of
    a pipeline unit's worker seconds on the reference machine. Without it the workers allocate as a plain Python process does.
    A value the user set in their dask config (any other number) is kept.
    """
    environ = dict(dask.config.get("distributed.nanny.pre-spawn-environ", default={}) or {})
    if str(environ.get("MALLOC_TRIM_THRESHOLD_")) == str(_DASK_MALLOC_TRIM):
        del environ["MALLOC_TRIM_THRESHOLD_"]
    return environ


_M_MMAP_THRESHOLD = -3  # glibc's mallopt parameter number
RELAXED_MMAP_THRESHOLD = 32 << 20  # bytes: allocations below come from the heap (reused), above are mmapped


def relax_malloc_thresholds() -> bool:
    """In a process started with ``MALLOC_TRIM_THRESHOLD_`` (workers of an existing dask cluster: distributed
    sets 65536 for its nannies' processes; gtg_data.fanout runs this on every worker before a verb's units) and no ``MALLOC_MMAP_THRESHOLD_``, raise glibc's fixed mmap threshold
    from 128 KiB to 32 MiB (``mallopt``), so a unit's NumPy temporaries reuse heap memory instead of being
    mmapped and page-faulted one by one: as fast as :func:`worker_environ`'s LocalCluster workers on the
    reference machine. True when it did; False elsewhere (not set, another C library, not Linux)."""
    if "MALLOC_TRIM_THRESHOLD_" not in os.environ or "MALLOC_MMAP_THRESHOLD_" in os.environ:
        return False
    import ctypes
    import ctypes.util

    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        return bool(libc.mallopt(_M_MMAP_THRESHOLD, RELAXED_MMAP_THRESHOLD))
    except (OSError, AttributeError):
        return False


@contextmanager
def dask_client(*, workers: int = 0, scheduler: str | None = None, memory_limit: str = "auto",
                allowed_failures: int = 1, connect_timeout_s: float = 30.0):
    """Yield a distributed Client; closes it (and the LocalCluster it started) on exit.

    Worker logs are silenced: a failing unit is reported once, by the runner, and recorded in the manifest.
    LocalCluster: `workers` processes (0 = CPU cores), one thread each (numpy/fcl work holds the GIL), so a
    worker holds one unit at a time; `memory_limit` per worker (the nanny restarts a worker above it).
    """
    from distributed import Client, LocalCluster

    address = scheduler_address(scheduler)
    # allowed-failures is read by the scheduler at start: effective for LocalCluster only (a remote
    # scheduler keeps its own setting). worker-saturation 1.0: a worker is given exactly as many tasks as
    # it has threads (one unit at a time), so a crashing unit rarely takes a queued, innocent unit with it.
    settings = {"distributed.scheduler.allowed-failures": int(allowed_failures),
                "distributed.scheduler.worker-saturation": 1.0}
    if not address:
        settings["distributed.nanny.pre-spawn-environ"] = worker_environ()
    quiet = _quiet_distributed_logs()
    client = cluster = None
    try:
        with dask.config.set(settings):
            if address:
                try:
                    client = Client(address, timeout=connect_timeout_s)
                except (OSError, TimeoutError) as exc:
                    raise GtgDataError(f"cannot reach the dask scheduler at {address}: {exc}") from exc
                log.info("using dask scheduler %s", address)
            else:
                n = int(workers) or (os.cpu_count() or 1)
                # loopback only; the scheduler's HTTP endpoint on a free port (":0"), so concurrent runs
                # never fight over 8787
                cluster = LocalCluster(n_workers=n, processes=True, threads_per_worker=1,
                                       memory_limit=memory_limit, host="127.0.0.1", dashboard_address=":0",
                                       silence_logs=logging.CRITICAL)
                client = Client(cluster)
                log.info("started a LocalCluster with %d worker process(es)", n)
            yield client
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
        quiet()
