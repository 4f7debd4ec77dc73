"""Scene-level folds of the ensemble: each member holds out its own ~10 % of the training scenes (sub:m5)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, kw_only=True)
class Fold:
    """Training and validation scenes of one ensemble member."""

    index: int
    train_scenes: tuple
    val_scenes: tuple


def scene_folds(scenes, n_models: int, *, val_fraction: float = 0.1, seed: int = 0) -> list[Fold]:
    """Rotating held-out scene sets: max(1, round(val_fraction * S)) scenes each, consecutive in a seeded order.

    With 100 scenes and 5 models this is the paper's 90/10 split with five disjoint validation sets; when
    n_models * n_val exceeds the scene count the rotation wraps, so held-out sets still differ.
    """
    scenes = np.unique(np.asarray(list(scenes), dtype=np.int64))
    n = len(scenes)
    if n < 2:
        raise ValueError(f"scene folds need at least 2 scenes (one to train on, one to validate), got {n}: "
                         f"{scenes.tolist()}")
    n_val = min(max(1, int(round(val_fraction * n))), n - 1)
    order = np.random.default_rng([seed, 0xF01D]).permutation(scenes)
    folds = []
    for i in range(n_models):
        pos = (i * n_val + np.arange(n_val)) % n
        val = np.sort(order[pos])
        train = np.setdiff1d(scenes, val)
        folds.append(Fold(index=i, train_scenes=tuple(int(s) for s in train), val_scenes=tuple(int(s) for s in val)))
    return folds
