"""Atomic file writes: an output is written beside its final name and renamed into place, so a crash never
leaves a half-written file (checkpoints, manifests, metrics, results)."""

from __future__ import annotations

import json
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield PATH.tmp to write; on success it replaces `path`, on an exception it is removed."""
    path = Path(path)
    tmp = path.with_suffix(path.suffix + ".tmp")
    try:
        yield tmp
        tmp.replace(path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_json(path: str | Path, obj, **dumps_kwargs) -> None:
    """json.dumps(obj, **dumps_kwargs) into `path`, atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(obj, **dumps_kwargs))
