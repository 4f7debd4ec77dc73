"""Seeded sampling of dense-label entries, per scene, streamed per object.

A scene's dense labels hold Np x 300 x 12 x 4 entries per object (millions). The sample is drawn
in two passes so that only one object's arrays are in memory at a time:

1. `stratum_counts` counts, per object, the originally valid and invalid entries;
2. `allocate` splits the scene's sample size over (object, stratum) cells with a multivariate
   hypergeometric draw -- exactly the marginal of a uniform sample without replacement from the
   pooled scene -- and `draw_entries` then picks that many entries uniformly inside each object.
"""

from __future__ import annotations

import numpy as np

from gtg_data.analysis.config import MismatchConfig

STRATUM_VALID = 0
STRATUM_INVALID = 1
_BLOCK_ENTRIES = 1 << 22  # entries scanned per block by draw_entries (bounds its temporary memory)


def original_validity(scores: np.ndarray, collision: np.ndarray) -> np.ndarray:
    """GraspNet's validity of dense entries: force closure at some mu (mu > 0) and no scene collision."""
    return (scores > 0) & ~collision


def stratum_counts(scores: np.ndarray, collision: np.ndarray) -> np.ndarray:
    """(2,) int64: number of originally valid and invalid entries of one object."""
    n_valid = int(np.count_nonzero(original_validity(scores, collision)))
    return np.array([n_valid, scores.size - n_valid], np.int64)


def scene_rng(seed: int, scene_id: int) -> np.random.Generator:
    """The generator of one scene's sample: independent of the order and placement of tasks."""
    return np.random.default_rng([int(seed), int(scene_id)])


def allocate(counts: np.ndarray, config: MismatchConfig, rng: np.random.Generator) -> np.ndarray:
    """Split the scene sample over objects and strata.

    counts: (K, 2) valid / invalid entries per object. Returns (K, 2) int64 numbers to draw.
    "uniform": N over all entries; "valid": N over valid entries; "stratified": round(N *
    valid_fraction) over valid and the rest over invalid entries, a stratum short of entries
    handing its shortfall to the other one. sample = 0 takes every entry (of the valid stratum
    only for "valid").
    """
    counts = np.asarray(counts, np.int64).reshape(-1, 2)
    n = config.sample
    if config.sampling == "valid":
        counts = counts * np.array([1, 0])
    if n == 0 or n >= counts.sum():
        return counts.copy()
    out = np.zeros_like(counts)
    if config.sampling in ("uniform", "valid"):
        out.ravel()[:] = rng.multivariate_hypergeometric(counts.ravel(), n)
        return out
    totals = counts.sum(axis=0)
    want_valid = int(round(n * config.valid_fraction))
    take_valid = min(want_valid, int(totals[0]))
    take_invalid = min(n - take_valid, int(totals[1]))
    take_valid = min(n - take_invalid, int(totals[0]))  # refill from the valid stratum if invalid is short
    out[:, 0] = rng.multivariate_hypergeometric(counts[:, 0], take_valid)
    out[:, 1] = rng.multivariate_hypergeometric(counts[:, 1], take_invalid)
    return out


def _draw_from_mask(mask: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
    """Sorted flat indices of k entries drawn uniformly without replacement from the True cells of mask."""
    flat = mask.reshape(-1)
    total = int(np.count_nonzero(flat))
    if k > total:
        raise ValueError(f"cannot draw {k} entries from {total}")
    if k == 0:
        return np.zeros(0, np.int64)
    ranks = np.sort(rng.choice(total, size=k, replace=False)) if k < total else np.arange(total)
    out = np.empty(k, np.int64)
    seen = 0  # True cells before the current block
    done = 0  # ranks resolved so far
    for start in range(0, flat.size, _BLOCK_ENTRIES):
        if done == k:
            break
        idx = np.flatnonzero(flat[start : start + _BLOCK_ENTRIES])
        stop = int(np.searchsorted(ranks, seen + len(idx), side="left"))
        out[done:stop] = idx[ranks[done:stop] - seen] + start
        done = stop
        seen += len(idx)
    return out


def draw_entries(
    scores: np.ndarray, collision: np.ndarray, *, k_valid: int, k_invalid: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Draw k_valid valid and k_invalid invalid entries of one object uniformly; (point, view, angle, depth) indices."""
    valid = original_validity(scores, collision)
    flat = np.concatenate([_draw_from_mask(valid, k_valid, rng), _draw_from_mask(~valid, k_invalid, rng)])
    flat.sort()
    p, v, a, d = np.unravel_index(flat, scores.shape)
    return p.astype(np.int32), v.astype(np.int16), a.astype(np.int8), d.astype(np.int8)
