"""Units of work (scene x camera x frame), their canonical order, keys and per-unit seeds."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from gtg_data.cameras import CAMERAS
from gtg_data.store.layout import unit_key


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
    cam = CAMERAS.index(unit.camera) if unit.camera in CAMERAS else sum(map(ord, unit.camera))
    ss = np.random.SeedSequence([int(recipe_seed), int(unit.scene), cam, int(unit.frame)])
    return int(ss.generate_state(1, dtype=np.uint32)[0])


def enumerate_units(scenes: Iterable[int], cameras: Iterable[str], frames: Iterable[int]) -> list[Unit]:
    """Every (scene, camera, frame) combination in canonical order (sorted by scene, camera, frame)."""
    return sorted(Unit(int(s), str(c), int(f)) for s in scenes for c in cameras for f in frames)
