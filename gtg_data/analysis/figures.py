"""PNG figures of a mismatch run, drawn from the merged counts (matplotlib, Agg backend)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import LogNorm  # noqa: E402

from gtg_data.analysis.stats import MismatchStats  # noqa: E402
from gtg_data.files import atomic_path  # noqa: E402

X_LABELS = {
    "score": "original GraspNet score (1.1 - mu; 0 scene-collided, -1 no force closure)",
    "mu": "original GraspNet friction coefficient mu (-1 = no force closure)",
}


def plot_mismatch(stats: MismatchStats, path: str | Path, title: str = "GraspNet labels vs recomputed") -> Path:
    """2-D histogram, log colour: original score (x) against recomputed quality (y), as fig:graspnet_mismatch."""
    path = Path(path)
    fig, ax = plt.subplots(figsize=(6.4, 5.0), dpi=120)
    h = stats.hist2d.T.astype(float)  # pcolormesh wants (y, x)
    if h.sum() > 0:
        mesh = ax.pcolormesh(
            stats.x_edges, stats.y_edges, np.ma.masked_equal(h, 0), norm=LogNorm(vmin=1, vmax=max(h.max(), 1)),
            cmap="viridis",
        )
        fig.colorbar(mesh, ax=ax, label="grasps (log)")
    ax.set_xlim(stats.x_edges[0], stats.x_edges[-1])
    ax.set_ylim(stats.y_edges[0], stats.y_edges[-1])
    ax.set_xlabel(X_LABELS[stats.config.x_axis])
    ax.set_ylabel("recomputed quality (-1 collision, -0.5 low quality, 0..1 feasible)")
    ax.set_title(f"{title} ({stats.rows} grasps)")
    ax.grid(alpha=0.2)
    fig.tight_layout()
    with atomic_path(path) as tmp:  # a crash never leaves a half-written PNG under the final name
        fig.savefig(tmp, format="png")
    plt.close(fig)
    return path


def plot_label_histogram(stats: MismatchStats, path: str | Path) -> Path:
    """Histogram of the recomputed scores, one series per camera, log count axis (as fig:data_hist)."""
    path = Path(path)
    fig, ax = plt.subplots(figsize=(6.4, 4.2), dpi=120)
    edges = stats.label_edges
    centres = 0.5 * (edges[1:] + edges[:-1])
    width = edges[1] - edges[0]
    cams = sorted(stats.label_hist)
    for i, cam in enumerate(cams):
        counts = stats.label_hist[cam]
        shift = (i - (len(cams) - 1) / 2) * width / max(len(cams), 1)
        ax.bar(centres + shift, counts, width=width / max(len(cams), 1), label=f"{cam} ({int(counts.sum())})")
    if any(v.sum() > 0 for v in stats.label_hist.values()):
        ax.set_yscale("log")
    ax.set_xlim(edges[0], edges[-1])
    ax.set_xlabel("recomputed score (-1 collision, -0.5 low quality, 0..1 feasible)")
    ax.set_ylabel("grasps (log)")
    ax.set_title("recomputed labels per camera")
    if cams:
        ax.legend()
    fig.tight_layout()
    with atomic_path(path) as tmp:  # a crash never leaves a half-written PNG under the final name
        fig.savefig(tmp, format="png")
    plt.close(fig)
    return path
