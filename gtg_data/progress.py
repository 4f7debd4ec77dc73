"""Progress bars for long work (tqdm), quiet when not on a terminal unless forced.

Long runs whose every step matters to the user (training epochs, simulation units) ask for `lines=True`:
off a terminal (a log file, a pipe, CI) they then print one plain line per step on stderr instead of
staying silent, e.g. ``member 0: epoch 3/10  train=0.0123 val=0.0150``.
"""

from __future__ import annotations

import sys
import time

from tqdm.auto import tqdm


class LineProgress:
    """tqdm's small interface (iterate, update, set_postfix, close) writing plain lines on stderr.

    A line is written on `update` at most every `min_interval` seconds (0: every step), always for the first
    and the last step, and on `close` when the last step's line was held back; `set_postfix` fields go on the
    next line (call it before the step's `update`, as a loop over the bar does at the end of its body).
    """

    def __init__(self, iterable=None, *, total=None, desc: str = "", unit: str = "it", min_interval: float = 0.0,
                 initial: int = 0):
        self.iterable = iterable
        self.total = total if total is not None else (len(iterable) if hasattr(iterable, "__len__") else None)
        self.desc, self.unit, self.min_interval = desc, unit, float(min_interval)
        self.n = int(initial)
        self._written = self.n  # step of the last line written
        self._postfix = ""
        self._last = -float("inf")
        self._t0 = time.perf_counter()

    def __iter__(self):
        for item in self.iterable:
            yield item
            self.update(1)
        self.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def _write(self) -> None:
        of = f"/{self.total}" if self.total is not None else ""
        head = f"{self.desc}: " if self.desc else ""
        post = f"  {self._postfix}" if self._postfix else ""
        print(f"{head}{self.unit} {self.n}{of}{post}  ({time.perf_counter() - self._t0:.1f} s)",
              file=sys.stderr, flush=True)
        self._last, self._written = time.perf_counter(), self.n

    def update(self, n: int = 1) -> None:
        self.n += int(n)
        if (time.perf_counter() - self._last >= self.min_interval or self._last < 0
                or (self.total is not None and self.n >= self.total)):
            self._write()

    def set_postfix(self, ordered_dict=None, refresh: bool = True, **kwargs) -> None:
        fields = {**(ordered_dict or {}), **kwargs}
        self._postfix = " ".join(f"{k}={v}" for k, v in fields.items())

    def refresh(self) -> None:
        """Write the current line now (tqdm redraws its bar): for news that is not a step, e.g. a unit done."""
        self._write()

    def close(self) -> None:
        if self.n != self._written:
            self._write()


def progress(iterable=None, *, total=None, desc: str = "", disable: bool | None = None, unit: str = "it",
             lines: bool = False, min_interval: float = 0.0, initial: int = 0):
    """A tqdm bar on stderr; disabled automatically when stderr is not a TTY (CI logs stay readable).

    With `lines=True` and `disable=None`, off a terminal it is a LineProgress (one plain line per step on
    stderr, at most every `min_interval` seconds) rather than nothing. `initial`: steps already done (a
    resumed run), counted in the position shown.
    """
    if disable is None:
        if not sys.stderr.isatty():
            if lines:
                return LineProgress(iterable, total=total, desc=desc, unit=unit, min_interval=min_interval,
                                    initial=initial)
            disable = True
        else:
            disable = False
    return tqdm(iterable, total=total, desc=desc, disable=disable, unit=unit, file=sys.stderr, dynamic_ncols=True,
                initial=initial)
