"""The one parser of id lists ("0-99", "0-9,20", [3, "5-7"]) used by recipes and every CLI flag that takes ids."""

from __future__ import annotations

import re
from collections.abc import Iterable

import numpy as np

_RANGE = re.compile(r"^\s*(\d+)\s*(?:-\s*(\d+))?\s*$")


def parse_ids(value, what: str = "ids") -> tuple[int, ...]:
    """Ids from `"0-99"`, `"0-9,20,30-31"`, an int or a list of ints/ranges; sorted, duplicates removed.

    ValueError naming `what` (a recipe key like `load.scenes` or a flag like `--scenes`) otherwise.
    """
    if isinstance(value, bool):
        raise ValueError(f"{what}: expected ids, got a boolean")
    if isinstance(value, (int, np.integer)):
        items: Iterable = [int(value)]
    elif isinstance(value, str):
        items = [p for p in value.split(",") if p.strip()]
    elif isinstance(value, (list, tuple)):
        items = value
    else:
        raise ValueError(f"{what}: expected a range string like '0-99' or a list of ints, got {value!r}")
    out: set[int] = set()
    for item in items:
        if isinstance(item, (int, np.integer)) and not isinstance(item, bool):
            ids = [int(item)]
        elif isinstance(item, str):
            m = _RANGE.match(item)
            if not m:
                raise ValueError(f"{what}: {item!r} is not an id or an 'a-b' range")
            a = int(m.group(1))
            b = int(m.group(2)) if m.group(2) is not None else a
            if b < a:
                raise ValueError(f"{what}: range {item!r} is empty (end before start)")
            ids = list(range(a, b + 1))
        else:
            raise ValueError(f"{what}: {item!r} is not an id or an 'a-b' range")
        if any(i < 0 for i in ids):
            raise ValueError(f"{what}: ids must be >= 0, got {item!r}")
        out.update(ids)
    if not out:
        raise ValueError(f"{what}: the list is empty")
    return tuple(sorted(out))


def format_ids(ids) -> str:
    """The short form parse_ids reads back: [0, 1, 2, 5, 7, 8] -> "0-2,5,7-8" ("none" when empty)."""
    vals = sorted({int(i) for i in ids})
    if not vals:
        return "none"
    parts, start, prev = [], vals[0], vals[0]
    for v in vals[1:] + [None]:
        if v is not None and v == prev + 1:
            prev = v
            continue
        parts.append(str(start) if start == prev else f"{start}-{prev}")
        if v is not None:
            start = prev = v
    return ",".join(parts)
