"""Seeded choice of the grasps to simulate: N per label class, the feasible N spread over score bins."""

from __future__ import annotations

import numpy as np

from gtg_data.label_classes import CLASS_COLLISION, CLASS_FEASIBLE, CLASS_LOW_QUALITY
from gtg_data.sim.stats import score_bin


def sample_per_class(cls: np.ndarray, score: np.ndarray, *, n: int, edges, rng: np.random.Generator) -> np.ndarray:
    """Sorted row indices: up to n collision, n low-quality and n feasible grasps, the feasible ones split
    evenly over the score bins (a bin short of grasps gives what it has). n = 0 takes every row."""
    cls = np.asarray(cls)
    if n <= 0:
        return np.arange(len(cls))
    picks = []
    for k in (CLASS_COLLISION, CLASS_LOW_QUALITY):
        idx = np.nonzero(cls == k)[0]
        picks.append(rng.choice(idx, min(n, len(idx)), replace=False) if len(idx) else idx)
    feas = np.nonzero(cls == CLASS_FEASIBLE)[0]
    bins = score_bin(np.asarray(score)[feas], edges)
    nb = len(edges) - 1
    share = [n // nb + (1 if i < n % nb else 0) for i in range(nb)]
    for i in range(nb):
        idx = feas[bins == i]
        picks.append(rng.choice(idx, min(share[i], len(idx)), replace=False) if len(idx) else idx)
    return np.sort(np.concatenate(picks).astype(np.int64))
