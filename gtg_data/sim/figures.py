"""The calibration figure: simulated success rate against the label score, one line per friction."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gtg_data.sim.stats import CLASS_NAMES


def plot_calibration(summary: dict, edges, path: str | Path, title: str = "physics check of the labels") -> None:
    """Success rate (95 % Wilson interval) per feasible score bin, plus the -1 and -0.5 classes at the left."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from gtg_data.label_classes import CLASS_COLLISION, CLASS_LOW_QUALITY

    centres = (np.asarray(edges[:-1]) + np.asarray(edges[1:])) / 2
    fig, ax = plt.subplots(figsize=(7, 4.5))
    xs_cls = {CLASS_COLLISION: -1.0, CLASS_LOW_QUALITY: -0.5}
    for k, (mu, s) in enumerate(summary["by_friction"].items()):
        color = f"C{k}"
        bins = list(s["by_score_bin"].values())
        y = np.array([b["rate"] if b["rate"] is not None else np.nan for b in bins], np.float64)
        lo = np.array([b["ci95"][0] if b["ci95"] else np.nan for b in bins])
        hi = np.array([b["ci95"][1] if b["ci95"] else np.nan for b in bins])
        ax.errorbar(centres + 0.01 * k, y, yerr=np.clip([y - lo, hi - y], 0, None), marker="o", color=color, capsize=3,
                    label=f"mu = {mu}")
        for cls, x in xs_cls.items():
            b = s["by_class"][CLASS_NAMES[cls]]
            if b["rate"] is None:
                continue
            err = np.clip([[b["rate"] - b["ci95"][0]], [b["ci95"][1] - b["rate"]]], 0, None)
            ax.errorbar([x + 0.01 * k], [b["rate"]], yerr=err,
                        marker="s", color=color, capsize=3, linestyle="none")
    ax.axvline(-0.25, color="0.7", lw=0.8)
    ax.set_xticks([-1.0, -0.5, *centres])
    ax.set_xticklabels(["-1\ncollision", "-0.5\nlow quality", *[f"{c:.2f}" for c in centres]])
    ax.set_xlabel("label score (feasible bins: centre)")
    ax.set_ylabel("simulated lift success rate")
    ax.set_ylim(-0.02, 1.02)
    ax.set_title(title)
    ax.legend(loc="upper left", fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
