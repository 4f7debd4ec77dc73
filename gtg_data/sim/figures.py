"""The calibration figure: simulated success rate against the label score, one line per friction.

Each point is a label class (-1, -0.5) or a feasible score bin with at least one trial, with its 95 %
Wilson interval and "n = trials" written beside it (with few trials the intervals are wide, and the
reader sees why); bins without trials are left out, their ticks too."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gtg_data.sim.stats import CLASS_NAMES


def calibration_points(summary: dict, edges) -> list[dict]:
    """Per friction and point: {mu, x, rate, lo, hi, n, kind ("class" or "bin"), label}; only the classes
    and feasible score bins that have trials."""
    from gtg_data.label_classes import CLASS_COLLISION, CLASS_LOW_QUALITY

    centres = (np.asarray(edges[:-1], np.float64) + np.asarray(edges[1:], np.float64)) / 2
    out = []
    for mu, s in summary["by_friction"].items():
        for cls, x, label in ((CLASS_COLLISION, -1.0, "-1\ncollision"), (CLASS_LOW_QUALITY, -0.5, "-0.5\nlow quality")):
            b = s["by_class"][CLASS_NAMES[cls]]
            if b["n"] and b["rate"] is not None:
                out.append(dict(mu=mu, x=x, rate=b["rate"], lo=b["ci95"][0], hi=b["ci95"][1], n=b["n"], kind="class",
                                label=label))
        for c, b in zip(centres, s["by_score_bin"].values()):
            if b["n"] and b["rate"] is not None:
                out.append(dict(mu=mu, x=float(c), rate=b["rate"], lo=b["ci95"][0], hi=b["ci95"][1], n=b["n"],
                                kind="bin", label=f"{c:.2f}"))
    return out


def plot_calibration(summary: dict, path: str | Path, *, edges, title: str = "physics check of the labels") -> None:
    """Success rate (95 % Wilson interval, n per point) per feasible score bin with trials, plus the -1 and
    -0.5 classes at the left."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pts = calibration_points(summary, edges)
    frictions = list(summary["by_friction"])
    fig, ax = plt.subplots(figsize=(7.5, 4.8), layout="constrained")
    dx = 0.012
    for k, mu in enumerate(frictions):
        color = f"C{k}"
        off = (k - (len(frictions) - 1) / 2) * dx
        mine = [p for p in pts if p["mu"] == mu]
        label = f"mu = {mu}"
        for kind, marker, ls in (("bin", "o", "-"), ("class", "s", "none")):
            sel = [p for p in mine if p["kind"] == kind]
            if not sel:
                continue
            x = np.array([p["x"] for p in sel]) + off
            y = np.array([p["rate"] for p in sel])
            err = np.clip([y - [p["lo"] for p in sel], np.array([p["hi"] for p in sel]) - y], 0, None)
            ax.errorbar(x, y, yerr=err, marker=marker, color=color, capsize=3, linestyle=ls, label=label)
            label = None  # one legend entry per friction
            for xi, yi, p in zip(x, y, sel):
                ax.annotate(f"n={p['n']}", (xi, yi), textcoords="offset points", xytext=(4, 5 + 9 * k),
                            fontsize=7, color=color)
    ax.axvline(-0.25, color="0.7", lw=0.8)
    ticks = {}
    for p in pts:
        ticks.setdefault(round(p["x"], 6), p["label"])
    xs = sorted(ticks)
    ax.set_xticks(xs)
    ax.set_xticklabels([ticks[x] for x in xs], fontsize=8)
    ax.set_xlim(-1.15, max(1.05, max(xs, default=1.0) + 0.08))
    ax.set_xlabel("label score (classes; feasible bins with trials: centre)")
    ax.set_ylabel("simulated lift success rate")
    ax.set_ylim(-0.04, 1.1)
    n_total = sum(int(s.get("trials", 0)) for s in summary["by_friction"].values())
    ax.set_title(f"{title} ({n_total} trials; bars: 95 % Wilson interval)", fontsize=10)
    if frictions:
        ax.legend(loc="upper left", fontsize=8)
    ax.grid(alpha=0.3)
    fig.savefig(path, dpi=120)
    plt.close(fig)
