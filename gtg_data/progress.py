"""Progress bars for long work (tqdm), quiet when not on a terminal unless forced."""

from __future__ import annotations

import sys

from tqdm.auto import tqdm


def progress(iterable=None, *, total=None, desc: str = "", disable: bool | None = None, unit: str = "it"):
    """A tqdm bar on stderr; disabled automatically when stderr is not a TTY (CI logs stay readable)."""
    if disable is None:
        disable = not sys.stderr.isatty()
    return tqdm(iterable, total=total, desc=desc, disable=disable, unit=unit, file=sys.stderr, dynamic_ncols=True)
