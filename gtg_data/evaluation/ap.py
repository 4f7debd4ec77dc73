"""Precision@k and AP of GraspNet-1Billion (graspnet.md §c.7).

P_mu(k) = #{ j <= min(k, n) : 0 < s_j <= mu } / k for k = 1..top_k, with the grasps sorted by confidence
(descending) and s_j their friction score (-1 for collided / empty / not force closure). The denominator
stays k when n < k. Frame AP = mean of the (top_k, len(mu)) matrix; AP_mu = mean of one column.
"""

from __future__ import annotations

import numpy as np


def precision_matrix(mu_scores_sorted: np.ndarray, mu_list, top_k: int = 50) -> np.ndarray:
    """(top_k, len(mu_list)) precision matrix of friction scores already sorted by confidence."""
    s = np.asarray(mu_scores_sorted, np.float64)[:top_k]
    mu = np.asarray(mu_list, np.float64)
    good = (s[:, None] > 0) & (s[:, None] <= mu[None, :] + 1e-9)  # (n, M)
    hits = np.zeros((top_k, len(mu)))
    if len(s):
        c = np.cumsum(good, axis=0)
        hits[: len(s)] = c
        hits[len(s):] = c[-1]
    return hits / np.arange(1, top_k + 1)[:, None]


def ap_summary(matrix: np.ndarray, mu_list, ap_mu=(0.8, 0.4)) -> dict[str, float]:
    """{"ap": mean, "ap_0.8": column mean, ...} of a precision matrix (or a stack of them, (..., top_k, M))."""
    m = np.asarray(matrix, np.float64)
    mu = [float(x) for x in mu_list]
    out = {"ap": float(m.mean())}
    for v in ap_mu:
        idx = int(np.argmin(np.abs(np.asarray(mu) - v)))
        if not np.isclose(mu[idx], v):
            raise ValueError(f"AP_{v}: {v} is not in the friction list {mu}")
        out[f"ap_{v}"] = float(m[..., idx].mean())
    return out
