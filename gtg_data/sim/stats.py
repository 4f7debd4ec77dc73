"""Success rates with binomial (Wilson score) confidence intervals, per label class and score bin."""

from __future__ import annotations

import math

import numpy as np

from gtg_data.label_classes import CLASS_COLLISION, CLASS_FEASIBLE, CLASS_LOW_QUALITY

CLASS_NAMES = {CLASS_COLLISION: "collision (-1)", CLASS_LOW_QUALITY: "low quality (-0.5)", CLASS_FEASIBLE: "feasible"}


def wilson_interval(successes: int, n: int, z: float = 1.959963984540054) -> tuple[float, float] | None:
    """Wilson score interval of a binomial proportion (95 % by default); None when n == 0."""
    if n <= 0:
        return None
    p = successes / n
    den = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return max(0.0, centre - half), min(1.0, centre + half)


def rate(success: np.ndarray) -> dict:
    """{n, successes, rate, ci95} of a boolean array."""
    s = np.asarray(success, bool)
    n, k = int(s.size), int(s.sum())
    ci = wilson_interval(k, n)
    return {"n": n, "successes": k, "rate": (k / n) if n else None, "ci95": list(ci) if ci else None}


def bin_labels(edges) -> list[str]:
    return [f"[{a:g}, {b:g}{']' if i == len(edges) - 2 else ')'}" for i, (a, b) in enumerate(zip(edges[:-1], edges[1:]))]


def score_bin(score: np.ndarray, edges) -> np.ndarray:
    """Bin index of feasible scores (last bin closed on the right); -1 outside [edges[0], edges[-1]]."""
    e = np.asarray(edges, np.float64)
    s = np.asarray(score, np.float64)
    idx = np.clip(np.searchsorted(e, s, side="right") - 1, 0, len(e) - 2)
    return np.where((s >= e[0]) & (s <= e[-1]), idx, -1)


def summarize(table: dict[str, np.ndarray], frictions, edges) -> dict:
    """Per friction: success per label class and per feasible score bin, agreement with force closure,
    outcome counts per class. `table` holds the sim.parquet columns as numpy arrays."""
    out = {}
    cls = table["label_cls"]
    labels = bin_labels(edges)
    bins = score_bin(table["label_score"], edges)
    for mu in frictions:
        at = np.isclose(table["friction"], mu)
        succ = table["success"][at]
        c = cls[at]
        per_class = {CLASS_NAMES[k]: rate(succ[c == k]) for k in (CLASS_COLLISION, CLASS_LOW_QUALITY, CLASS_FEASIBLE)}
        feas = c == CLASS_FEASIBLE
        per_bin = {lab: rate(succ[feas & (bins[at] == i)]) for i, lab in enumerate(labels)}
        fc = table["force_closure"][at]
        agree = succ == fc
        outcomes = {}
        for k in (CLASS_COLLISION, CLASS_LOW_QUALITY, CLASS_FEASIBLE):
            names, counts = np.unique(table["outcome"][at][c == k], return_counts=True)
            outcomes[CLASS_NAMES[k]] = {str(a): int(b) for a, b in zip(names, counts)}
        out[f"{mu:g}"] = {
            "trials": int(at.sum()),
            "by_class": per_class,
            "by_score_bin": per_bin,
            "force_closure_agreement": {
                "agreement": float(agree.mean()) if agree.size else None,
                "fc_and_success": int((fc & succ).sum()), "fc_and_failure": int((fc & ~succ).sum()),
                "no_fc_and_success": int((~fc & succ).sum()), "no_fc_and_failure": int((~fc & ~succ).sum()),
                "success_given_fc": rate(succ[fc]), "success_given_no_fc": rate(succ[~fc]),
            },
            "outcomes_by_class": outcomes,
        }
    return out
