"""Units of work (scene x camera x frame), their canonical order, keys and per-unit seeds."""

from __future__ import annotations

import re
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from gtg_data.store.layout import unit_key

CAMERA_ORDER = ("kinect", "realsense")  # canonical camera order (alphabetical, as the store sorts units)


@dataclass(frozen=True, order=True)
class Unit:
    """One task of the pipeline: frame `frame` of camera `camera` in scene `scene`."""

    scene: int
    camera: str
    frame: int

    @property
    def key(self) -> str:
        """Store key of this unit (gtg_data.store's canonical form): `s0003_kinect_f0000`."""
        return unit_key(self.scene, self.camera, self.frame)


def unit_seed(recipe_seed: int, unit: Unit) -> int:
    """Seed of every random choice made for `unit`: a function of (recipe seed, scene, camera, frame) only.

    Independent of the order or the worker a unit runs on, so a resumed run equals an uninterrupted one.
    """
    cam = CAMERA_ORDER.index(unit.camera) if unit.camera in CAMERA_ORDER else sum(map(ord, unit.camera))
    ss = np.random.SeedSequence([int(recipe_seed), int(unit.scene), cam, int(unit.frame)])
    return int(ss.generate_state(1, dtype=np.uint32)[0])


_RANGE = re.compile(r"^\s*(\d+)\s*(?:-\s*(\d+))?\s*$")


def parse_id_list(value, what: str = "ids") -> tuple[int, ...]:
    """Ids from `"0-99"`, `"0-9,20,30-31"`, an int or a list of ints/ranges; sorted, duplicates removed."""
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


def enumerate_units(scenes: Iterable[int], cameras: Iterable[str], frames: Iterable[int]) -> list[Unit]:
    """Every (scene, camera, frame) combination in canonical order (sorted by scene, camera, frame)."""
    return sorted(Unit(int(s), str(c), int(f)) for s in scenes for c in cameras for f in frames)
