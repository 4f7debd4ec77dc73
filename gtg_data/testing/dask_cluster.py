"""A real dask cluster on loopback for tests and benchmarks: `dask scheduler` + N `dask worker` processes.

    with loopback_cluster(tmp_path, workers=2, env=extra_env) as cluster:
        cluster.address          # tcp://127.0.0.1:PORT, for run.scheduler / --scheduler
        cluster.worker_pids()    # the worker processes (not their nannies): what a kill -9 test kills

Each worker runs one process with one thread (as the pipeline's workers do) under a nanny, which restarts
a killed worker. Everything is stopped when the block ends. `dask_cli()` is None when the `dask` command
is not installed next to this Python.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path


def dask_cli() -> list[str] | None:
    exe = Path(sys.executable).with_name("dask")
    return [str(exe)] if exe.exists() else None


@dataclass
class LoopbackCluster:
    address: str

    def worker_pids(self) -> list[int]:
        from distributed import Client

        with Client(self.address, timeout=30) as c:
            return sorted(int(pid) for pid in c.run(os.getpid).values())


@contextmanager
def loopback_cluster(workdir: Path, *, workers: int = 2, env: dict | None = None, memory_limit: str = "2GiB"):
    """Start the scheduler and `workers` workers (processes inherit os.environ + env, and this checkout on
    PYTHONPATH); yield a LoopbackCluster; stop them all."""
    cli = dask_cli()
    if cli is None:
        raise RuntimeError("the `dask` command is not installed next to this Python")
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    sched_file = workdir / "scheduler.json"
    package_parent = str(Path(__file__).resolve().parents[2])
    full_env = {**os.environ, **(env or {}),
                "PYTHONPATH": os.pathsep.join([package_parent, os.environ.get("PYTHONPATH", "")])}
    procs: list[subprocess.Popen] = []
    log = open(workdir / "dask.log", "wb")

    def spawn(args):
        procs.append(subprocess.Popen(cli + args, env=full_env, stdout=log, stderr=log, start_new_session=True))

    try:
        spawn(["scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard", "--scheduler-file", str(sched_file)])
        deadline = time.time() + 60
        while not sched_file.exists() and time.time() < deadline:
            time.sleep(0.1)
        if not sched_file.exists():
            raise RuntimeError(f"dask scheduler did not start (see {workdir / 'dask.log'})")
        time.sleep(0.2)
        address = json.loads(sched_file.read_text())["address"]
        for _ in range(workers):
            spawn(["worker", "--scheduler-file", str(sched_file), "--nworkers", "1", "--nthreads", "1",
                   "--host", "127.0.0.1", "--no-dashboard", "--memory-limit", memory_limit])
        from distributed import Client

        with Client(address, timeout=30) as c:
            c.wait_for_workers(workers, timeout=120)
        yield LoopbackCluster(address)
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
        for p in procs:
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait(timeout=5)
        log.close()
