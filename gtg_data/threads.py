"""One thread count for every pool a scoring process uses: numba's kernels, NumPy's BLAS and (when loaded)
torch's intra-op threads, set together without importing torch.

NumPy's OpenBLAS has no Python call for its thread count; it is set through the library's own C entry point
(``openblas_set_num_threads``, found in the process's loaded libraries on Linux). Where that cannot be found
(another BLAS, another system) the BLAS keeps its count, logged once; the scores are the same either way.
"""

from __future__ import annotations

import ctypes
import logging
import sys

log = logging.getLogger(__name__)

_BLAS_SETTERS = ("scipy_openblas_set_num_threads64_", "scipy_openblas_set_num_threads",
                 "openblas_set_num_threads64_", "openblas_set_num_threads")
_BLAS_GETTERS = ("scipy_openblas_get_num_threads64_", "scipy_openblas_get_num_threads",
                 "openblas_get_num_threads64_", "openblas_get_num_threads")
_blas: tuple | None = None


def _openblas_libraries() -> list[str]:
    """Paths of the OpenBLAS libraries mapped into this process (Linux: /proc/self/maps)."""
    import numpy  # noqa: F401  (its BLAS must be loaded to be found)

    try:
        with open("/proc/self/maps") as f:
            paths = {line.split()[-1] for line in f if "openblas" in line.lower() and "/" in line}
    except OSError:
        return []
    return sorted(paths)


def _blas_functions() -> tuple:
    """(setters of every loaded OpenBLAS, getter of the first: NumPy's), or ((), None)."""
    global _blas
    if _blas is None:
        setters, getter = [], None
        for path in _openblas_libraries():
            try:
                lib = ctypes.CDLL(path)
            except OSError:
                continue
            setter = next((getattr(lib, n) for n in _BLAS_SETTERS if hasattr(lib, n)), None)
            get = next((getattr(lib, n) for n in _BLAS_GETTERS if hasattr(lib, n)), None)
            if setter is not None and get is not None:
                setter.argtypes, setter.restype, get.restype = [ctypes.c_int], None, ctypes.c_int
                setters.append(setter)
                getter = getter or get
        if not setters:
            log.info("NumPy's BLAS thread count cannot be set here (no OpenBLAS entry point found)")
        _blas = (tuple(setters), getter)
    return _blas


def blas_threads() -> int | None:
    """NumPy's BLAS thread count (None: unknown)."""
    getter = _blas_functions()[1]
    return int(getter()) if getter is not None else None


def set_threads(n: int | None) -> int:
    """Use `n` threads (None: leave every pool as it is) in numba's kernels, NumPy's BLAS and torch (only when
    torch is already imported: this never imports it). Returns the kernels' count in force."""
    from gtg_data import jit

    if n is None:
        return jit.set_threads(None)
    n = int(n)
    if n < 1:
        raise ValueError(f"threads must be >= 1, got {n}")
    count = jit.set_threads(n)
    for setter in _blas_functions()[0]:
        setter(n)
    torch = sys.modules.get("torch")
    if torch is not None and torch.get_num_threads() != n:
        torch.set_num_threads(n)
    return count


def get_threads() -> int:
    """The kernels' thread count (numba's), which set_threads keeps the BLAS's and torch's equal to."""
    from gtg_data import jit

    return jit.set_threads(None)


class blas_threads_limited:
    """Context manager: NumPy's BLAS on `n` threads inside, its count before restored after (the scorer's
    threads each run whole batches, so each of their matmuls must stay on its own core)."""

    def __init__(self, n: int = 1):
        self.n = int(n)
        self.before = None

    def __enter__(self):
        setters, getter = _blas_functions()
        if getter is not None:
            self.before = int(getter())
            if self.before != self.n:
                for setter in setters:
                    setter(self.n)
        return self

    def __exit__(self, *exc):
        if self.before is not None and self.before != self.n:
            for setter in _blas_functions()[0]:
                setter(self.before)
        return False
