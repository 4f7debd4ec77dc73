"""Dask client for a mismatch run, with the options of `gtg-data run` (--workers / --scheduler).

Same behaviour as gtg_data.pipeline.cluster.dask_client: an explicit scheduler address, else
$DASK_SCHEDULER_ADDRESS, else a process-based LocalCluster with one thread per worker (numpy/fcl work
holds the GIL). Kept here rather than imported because importing gtg_data.pipeline pulls in the whole
dataset pipeline (candidates, graphs, store) that the analysis does not use.
"""

from __future__ import annotations

import logging
import os
from contextlib import contextmanager

from gtg_data.errors import GtgDataError

log = logging.getLogger(__name__)


def scheduler_address(explicit: str | None) -> str | None:
    """The scheduler to use: the explicit address, else $DASK_SCHEDULER_ADDRESS, else None (LocalCluster)."""
    return explicit or os.environ.get("DASK_SCHEDULER_ADDRESS") or None


@contextmanager
def dask_client(workers: int = 0, scheduler: str | None = None, connect_timeout_s: float = 30.0):
    """Yield a distributed Client (LocalCluster of `workers` processes, 0 = CPU cores); closed on exit."""
    import dask
    from distributed import Client, LocalCluster

    address = scheduler_address(scheduler)
    dlog = logging.getLogger("distributed")  # the in-process scheduler's INFO chatter stays out of reports
    if not log.isEnabledFor(logging.DEBUG):
        dlog.setLevel(logging.WARNING)
    with dask.config.set({"distributed.worker.daemon": False}):
        if address:
            try:
                client = Client(address, timeout=connect_timeout_s)
            except (OSError, TimeoutError) as exc:
                raise GtgDataError(f"cannot reach the dask scheduler at {address}: {exc}") from exc
            cluster = None
            log.info("using dask scheduler %s", address)
        else:
            n = int(workers) or (os.cpu_count() or 1)
            cluster = LocalCluster(n_workers=n, processes=True, threads_per_worker=1, dashboard_address=None,
                                   scheduler_kwargs={"dashboard": False},  # no web server (port clashes)
                                   silence_logs=logging.ERROR)
            client = Client(cluster)
            log.info("started a LocalCluster with %d worker process(es)", n)
        try:
            yield client
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
