"""Compiled hot loops: numba's ``njit`` with an on-disk cache every process can reuse.

Every kernel in gtg-data is a module-level function decorated with :func:`kernel` (or
:func:`parallel_kernel`), written next to the NumPy reference it must equal (the tests compare them on
seeded data). Compiled machine code is cached on disk (``cache=True``), so a user pays numba's
compilation once per machine and version, not once per process, and dask workers load the cached code
on their first task instead of recompiling per task (the dispatchers live at module level, so a worker
process compiles or loads each kernel at most once).

Where the cache goes: numba writes next to the source (``__pycache__``) when that folder is writable.
For a read-only install (a system site-packages, a container image), and when ``NUMBA_CACHE_DIR`` is
not set, this module points numba at ``$XDG_CACHE_HOME/gtg-data/numba`` (``~/.cache/gtg-data/numba``)
before numba is imported; an explicit ``NUMBA_CACHE_DIR`` always wins.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

_PACKAGE_DIR = Path(__file__).resolve().parent


def user_cache_dir() -> Path:
    """The fallback cache folder for compiled kernels: ``$XDG_CACHE_HOME/gtg-data/numba``."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "gtg-data" / "numba"


def _configure_cache_dir() -> None:
    if os.environ.get("NUMBA_CACHE_DIR"):
        return
    if os.access(_PACKAGE_DIR, os.W_OK):
        return
    folder = user_cache_dir()
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return  # numba then falls back to its own user-wide locator, or compiles without a cache
    os.environ["NUMBA_CACHE_DIR"] = str(folder)


_configure_cache_dir()

import warnings  # noqa: E402

import numba  # noqa: E402  (after the cache folder is chosen: numba reads it at import)

# numba tries its TBB threading layer first and warns, on every process's first parallel kernel, when the
# installed TBB is too old; it then runs on the next layer (OpenMP or its own workqueue) and the results
# are the same, so the warning is only noise for a user.
warnings.filterwarnings("ignore", message="The TBB threading layer requires TBB version", category=numba.NumbaWarning)

prange = numba.prange


def _start_thread_pool() -> None:
    """Start numba's thread pool now, leaving torch's intra-op thread count as it was.

    numba's OpenMP threading layer sets the process's OpenMP thread count when its pool starts (at the first
    parallel kernel call), and torch shares that OpenMP runtime. A pool started in the middle of a run would
    silently change torch's thread count: the user's `--threads` is lost, and the float summation order of
    torch's matmuls changes between two calls of one run (a resumed training then no longer reproduces the
    uninterrupted one). Starting the pool when this module is imported, with torch's count put back if torch
    is already loaded, makes the change happen before any computation, and never again.
    """
    import sys

    from numba.np.ufunc import parallel

    torch = sys.modules.get("torch")
    before = torch.get_num_threads() if torch is not None else None
    parallel._launch_threads()
    if torch is not None and torch.get_num_threads() != before:
        torch.set_num_threads(before)


_start_thread_pool()


def kernel(fn=None, **options):
    """``numba.njit`` with the project's defaults: cached on disk, GIL released (threads can share work).

    Use as ``@kernel`` or ``@kernel(fastmath=False, ...)``. ``fastmath`` is never on by default: kernels
    must give the NumPy reference's results, bit for bit where the callers say so.
    """
    settings = {"cache": True, "nogil": True, **options}
    if fn is None:
        return lambda f: numba.njit(**settings)(f)
    return numba.njit(**settings)(fn)


def parallel_kernel(fn=None, **options):
    """:func:`kernel` with ``parallel=True``: loops written with :data:`prange` run on numba's threads.

    The thread count follows :func:`set_threads` (default: numba's, i.e. the cores it sees).
    """
    return kernel(fn, parallel=True, **options)


def set_threads(n: int | None) -> int:
    """Cap the threads parallel kernels use (None: every core numba sees); returns the count in force."""
    if n is not None:
        numba.set_num_threads(max(1, min(int(n), numba.config.NUMBA_NUM_THREADS)))
    return numba.get_num_threads()


@contextlib.contextmanager
def kernel_threads(n: int | None):
    """Inside the block, parallel kernels called from this thread run on `n` threads (None or 0: as they are);
    the count before is restored after. numba's count is per calling thread, so concurrent tasks of a
    thread pool each keep their own. Results do not depend on it (the kernels write each item's output from
    one thread)."""
    if not n:
        yield set_threads(None)
        return
    before = set_threads(None)
    try:
        yield set_threads(n)
    finally:
        set_threads(before)


def cache_dir() -> str | None:
    """Where compiled kernels are cached when not next to the source (None: beside the source)."""
    return os.environ.get("NUMBA_CACHE_DIR") or None


def load_cached_kernels(module_names) -> int:
    """Load, from numba's on-disk cache, every compiled overload of the kernels in these modules.

    A process otherwise loads each kernel at its first call (about 0.03 s a kernel, ~0.5 s over the 17 kernels
    of one pipeline unit). A dask worker calls this once at start-up (``gtg_data.pipeline.stages.warm_up``) so
    its first unit costs what every later one does. Only overloads whose cache entry matches the current
    source and machine are loaded (nothing is compiled, unless such a cache file cannot be read). A numba
    whose cache internals differ from the ones read here (they may change between numba versions) loads
    nothing here, and the kernels load at their first call as before. Returns the number of overloads loaded.
    """
    import importlib

    from numba.core.registry import CPUDispatcher

    loaded = 0
    for name in module_names:
        module = importlib.import_module(name)
        for obj in list(vars(module).values()):
            if not isinstance(obj, CPUDispatcher) or obj.__module__ != module.__name__:
                continue
            loaded += _load_cached_overloads(obj)
    return loaded


def _load_cached_overloads(dispatcher) -> int:
    try:
        cache = dispatcher._cache
        index = cache._cache_file._load_index()
        codegen = dispatcher.targetctx.codegen()
        signatures = [key[0] for key in index if key == cache._index_key(key[0], codegen)]
    except Exception:  # noqa: BLE001 - a numba whose cache internals differ: the kernel loads at first call
        return 0
    loaded = 0
    for signature in signatures:
        if tuple(signature) in dispatcher.overloads:
            continue
        dispatcher.compile(signature)  # the entry matched this source and machine: a cache load, not a compile
        loaded += 1
    return loaded
