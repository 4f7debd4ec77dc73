"""run_units: one function over many unit tasks, with one failure policy, one progress bar and one place
where `--scheduler`, `--workers` and $DASK_SCHEDULER_ADDRESS are honoured.

Every verb that works unit by unit (run, simulate, mismatch, verify, evaluate) fans its tasks out here.
Where they run (`resolve_scheduler`):

- an address (``tcp://HOST:8786``, or $DASK_SCHEDULER_ADDRESS when no scheduler is named): that dask cluster;
- ``"inline"``: this process, one task after another (tiny work, tests, debugging; no dask);
- ``"threads"``: a thread pool of `workers` threads in this process (work that releases the GIL);
- nothing named: a dask LocalCluster of `workers` processes (0 = one per CPU core), one thread each
  (`gtg_data.cluster.dask_client`); `workers=None` with nothing named means "inline".

What a failing task does (`on_error`):

- ``"record"``: its outcome holds the one-line error and the traceback; the other tasks go on (a worker death
  is a `KilledWorker` error of the task it was running, once the scheduler gives that task up);
- ``"raise"``: the first error propagates (the task's own exception, pickled back from a worker) and the
  tasks not finished yet are cancelled.
"""

from __future__ import annotations

import functools
import logging
import os
import traceback
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from time import perf_counter
from typing import Any

log = logging.getLogger(__name__)

INLINE = "inline"  # this process, one task after another
THREADS = "threads"  # a thread pool in this process
LOCAL = "local"  # a dask LocalCluster of worker processes (the default)
ON_ERROR = ("record", "raise")


@dataclass(frozen=True, kw_only=True)
class Outcome:
    """What became of one task: its result, or the error it ended with (on_error="record")."""

    task: Any
    result: Any = None
    error: str | None = None  # one line, e.g. "ValueError: bad frame"; None when the task succeeded
    traceback: str = ""  # the formatted traceback of the error ("" when it succeeded)

    @property
    def ok(self) -> bool:
        return self.error is None


def describe_failure(exc: BaseException) -> str:
    """One line naming what went wrong in a task; a worker crash (KilledWorker) says so plainly."""
    name = type(exc).__name__
    if name == "KilledWorker":
        return f"KilledWorker: the worker process died while running this unit ({exc})"
    text = str(exc).strip().splitlines()
    return f"{name}: {text[0] if text else '(no message)'}"


def resolve_scheduler(scheduler: str | None, workers: int | None) -> str:
    """Where run_units runs: "inline", "threads", a scheduler address, or "local" (a LocalCluster).

    A named scheduler wins; else $DASK_SCHEDULER_ADDRESS; else "inline" when `workers` is None, else "local".
    """
    from gtg_data.cluster import scheduler_address

    if scheduler in (INLINE, THREADS, LOCAL):
        return scheduler
    address = scheduler_address(scheduler or None)
    if address:
        return address
    return INLINE if workers is None else LOCAL


def run_units(fn: Callable, tasks: Sequence, *, workers: int | None = 0, scheduler: str | None = None,
              on_error: str = "record", progress: bool | None = None, desc: str = "units", unit: str = "unit",
              retries: int = 0, allowed_failures: int = 1, memory_limit: str = "auto",
              setup: Callable[[], Any] | None = None, on_done: Callable[[Outcome], Any] | None = None,
              events: Callable[[Any], Any] | None = None, phases: dict[str, float] | None = None) -> list[Outcome]:
    """Run ``fn(task)`` for every task; returns one Outcome per task, in task order.

    `fn` must be importable by the workers (a module-level function, or a functools.partial of one).
    `retries`: extra tries of a failed task (on dask also after a worker death); `allowed_failures`: worker
    deaths one task may cause before the LocalCluster's scheduler gives it up (KilledWorker).
    `setup()`: run once on every worker process first (e.g. importing the libraries in parallel).
    `on_done(outcome)`: called in this process as each task finishes (completion order); an exception it
    raises cancels the tasks left and propagates. `events(event)`: progress news sent by the tasks
    themselves; `fn` is then called as ``fn(task, report=...)`` and a task calls ``report(event)``
    (through a distributed Queue on dask). `progress`: the bar over tasks (None: on a terminal only).
    `phases`: filled with the driver's seconds for "cluster start", "units" and "cluster stop".
    """
    if on_error not in ON_ERROR:
        raise ValueError(f"on_error must be one of {ON_ERROR}, got {on_error!r}")
    if workers is not None and int(workers) < 0:
        raise ValueError(f"workers must be >= 0, got {workers}")
    if int(retries) < 0:
        raise ValueError(f"retries must be >= 0, got {retries}")
    tasks = list(tasks)
    phases = {} if phases is None else phases
    where = resolve_scheduler(scheduler, workers)
    if not tasks:
        return []
    from gtg_data.progress import progress as progress_bar

    bar = progress_bar(total=len(tasks), desc=desc, unit=unit,
                       disable=None if progress is None else not progress)
    outcomes: list[Outcome | None] = [None] * len(tasks)

    def finish(i: int, outcome: Outcome) -> None:
        outcomes[i] = outcome
        if not outcome.ok:
            log.debug("task %d failed: %s", i, outcome.error)
        bar.update(1)
        if on_done is not None:
            on_done(outcome)

    try:
        if where in (INLINE, THREADS):
            t = perf_counter()
            if setup is not None:
                setup()
            phases["cluster start"] = perf_counter() - t
            t = perf_counter()
            call = fn if events is None else functools.partial(fn, report=events)
            if where == INLINE:
                _run_inline(call, tasks, on_error, int(retries), finish)
            else:
                n = int(workers or 0) or (os.cpu_count() or 1)
                _run_threads(call, tasks, on_error, int(retries), finish, n)
            phases["units"] = perf_counter() - t
            phases["cluster stop"] = 0.0
        else:
            _run_dask(fn, tasks, where=where, workers=int(workers or 0), on_error=on_error, retries=int(retries),
                      allowed_failures=int(allowed_failures), memory_limit=memory_limit, setup=setup,
                      events=events, finish=finish, phases=phases)
    finally:
        bar.close()
    return outcomes  # type: ignore[return-value]


def _failed(task, exc: BaseException) -> Outcome:
    return Outcome(task=task, error=describe_failure(exc), traceback="".join(traceback.format_exception(exc)))


def _call_with_retries(call, task, retries: int):
    for attempt in range(retries + 1):
        try:
            return call(task)
        except (KeyboardInterrupt, SystemExit):
            raise
        except Exception:
            if attempt == retries:
                raise
            log.debug("task failed, retrying (%d of %d)", attempt + 1, retries, exc_info=True)
    raise AssertionError("unreachable")


def _run_inline(call, tasks, on_error: str, retries: int, finish) -> None:
    for i, task in enumerate(tasks):
        try:
            result = _call_with_retries(call, task, retries)
        except (KeyboardInterrupt, SystemExit):
            raise
        except Exception as exc:  # noqa: BLE001 - the policy decides: record and go on, or propagate
            if on_error == "raise":
                raise
            finish(i, _failed(task, exc))
            continue
        finish(i, Outcome(task=task, result=result))


def _run_threads(call, tasks, on_error: str, retries: int, finish, n: int) -> None:
    from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait

    pool = ThreadPoolExecutor(max_workers=n, thread_name_prefix="gtg-unit")
    futures = {pool.submit(_call_with_retries, call, task, retries): i for i, task in enumerate(tasks)}
    try:
        pending = set(futures)
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for fut in sorted(done, key=futures.__getitem__):
                i = futures[fut]
                exc = fut.exception()
                if exc is None:
                    finish(i, Outcome(task=tasks[i], result=fut.result()))
                elif on_error == "raise" or isinstance(exc, (KeyboardInterrupt, SystemExit)):
                    raise exc
                else:
                    finish(i, _failed(tasks[i], exc))
    finally:
        pool.shutdown(wait=True, cancel_futures=True)  # tasks not started are dropped; running ones end


class _QueueReport:
    """A task's `report` on dask: puts each event into the run's distributed Queue (picklable by name)."""

    def __init__(self, name: str):
        self.name = name
        self._put = None

    def __getstate__(self):
        return {"name": self.name}

    def __setstate__(self, state):
        self.name, self._put = state["name"], None

    def __call__(self, event) -> None:
        if self._put is None:
            from distributed import Queue

            self._put = Queue(self.name).put
        self._put(event)


def _run_dask(fn, tasks, *, where: str, workers: int, on_error: str, retries: int, allowed_failures: int,
              memory_limit: str, setup, events, finish, phases) -> None:
    from distributed import as_completed, wait

    from gtg_data.cluster import dask_client, relax_malloc_thresholds

    t = perf_counter()
    with dask_client(workers=workers, scheduler=None if where == LOCAL else where, memory_limit=memory_limit,
                     allowed_failures=allowed_failures) as client:
        client.run(relax_malloc_thresholds)  # workers of an existing cluster; LocalCluster's start without it
        if setup is not None:
            client.run(setup)
        phases["cluster start"] = perf_counter() - t
        t = perf_counter()
        token = uuid.uuid4().hex[:8]
        queue = None
        call = fn
        if events is not None:
            from distributed import Queue

            queue = Queue(f"gtg-progress-{token}", client=client)
            call = functools.partial(fn, report=_QueueReport(queue.name))
        # one task group (key prefix gtg_<fn>): the scheduler queues the tasks centrally and hands a worker a
        # new task only when it is free (worker-saturation 1.0, set by dask_client)
        name = getattr(fn, "__name__", None) or getattr(getattr(fn, "func", None), "__name__", "task")
        keys = [f"gtg_{name}-{token}-{i}" for i in range(len(tasks))]
        futures = client.map(call, tasks, key=keys, retries=retries, pure=False)
        index = {fut.key: i for i, fut in enumerate(futures)}

        def drain() -> None:
            if queue is not None and queue.qsize():
                for e in queue.get(batch=True):
                    events(e)

        def settle(fut) -> None:
            i = index[fut.key]
            try:
                result = fut.result()  # gtg-data errors pickle: a worker's error is raised here
            except (KeyboardInterrupt, SystemExit):
                raise
            except Exception as exc:  # noqa: BLE001 - the policy decides
                if on_error == "raise":
                    raise
                fut.release()
                finish(i, _failed(tasks[i], exc))
                return
            fut.release()
            finish(i, Outcome(task=tasks[i], result=result))

        try:
            if queue is None:
                for fut in as_completed(futures):
                    settle(fut)
            else:
                pending = set(futures)
                while pending:
                    try:
                        finished, pending = wait(list(pending), timeout=0.5, return_when="FIRST_COMPLETED")
                    except TimeoutError:
                        finished = set()
                    drain()
                    for fut in sorted(finished, key=lambda f: index[f.key]):
                        settle(fut)
                drain()
        except BaseException:
            client.cancel(futures)  # the tasks left never run (or are stopped) before the cluster goes
            raise
        finally:
            phases["units"] = perf_counter() - t
            t = perf_counter()
    phases["cluster stop"] = perf_counter() - t
