"""A task function for tests of gtg_data.fanout.run_units, importable by dask workers (it lives in the package).

A task is a tuple naming what it does:
  ("ok", x)              -> returns x * 2
  ("fail", message)      -> raises ValueError(message)
  ("crash",)             -> the worker process dies (os._exit), as a segfault in a native library would
  ("mark", path, delay)  -> sleeps `delay` seconds, then creates the file `path` and returns it
"""

from __future__ import annotations

import os
import time
from pathlib import Path


def sample_task(task: tuple, report=None):
    """Do what `task` names (above); with `report` given, report {"task": task[0]} first."""
    if report is not None:
        report({"task": task[0]})
    kind = task[0]
    if kind == "ok":
        return task[1] * 2
    if kind == "fail":
        raise ValueError(task[1])
    if kind == "crash":
        os._exit(13)
    if kind == "mark":
        time.sleep(float(task[2]))
        Path(task[1]).touch()
        return str(task[1])
    raise ValueError(f"unknown sample task {task!r}")
