"""Units of work (scene x camera x frame), their canonical order, keys and per-unit seeds."""

from __future__ import annotations

import numpy as np

from gtg_data.store.format.layout import UnitSpec
from gtg_data.unit_plan import enumerate_units  # the one planner's combination (canonical order)

Unit = UnitSpec  # a task of the pipeline is one unit of the store: one unit key type (scene, camera, frame, .key)


def unit_seed(recipe_seed: int, unit: Unit) -> int:
    """Seed of every random choice made for `unit`: a function of (recipe seed, scene, camera, frame) only.

    Independent of the order or the worker a unit runs on, so a resumed run equals an uninterrupted one.
    """
    ss = np.random.SeedSequence([int(recipe_seed), int(unit.scene), unit.camera_code, int(unit.frame)])
    return int(ss.generate_state(1, dtype=np.uint32)[0])


__all__ = ["Unit", "unit_seed", "enumerate_units"]
