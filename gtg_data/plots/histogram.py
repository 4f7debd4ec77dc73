"""The score histogram of a store (paper fig:data_hist): one bar per camera side by side in each score bin,
log counts, and each camera's class shares under the plot (never over a bar)."""

from __future__ import annotations

import numpy as np

from gtg_data.cameras import CAMERAS
from gtg_data.label_classes import CLASS_NAMES

CAMERA_LABELS = {"kinect": "Kinect", "realsense": "RealSense"}
CAMERA_COLOURS = {"kinect": "#1f5fbf", "realsense": "#e08a00"}  # blue / orange: distinct, also in grey print


def class_share_text(stats: dict) -> str:
    """Lines "camera: collision 62.1 %, low_quality 20.0 %, feasible 17.9 % (n)" from stats["class_counts"]."""
    lines = []
    per = {cam: c for cam, c in stats.get("class_counts", {}).items() if sum(c.values())}
    if len([cam for cam in per if cam != "all"]) == 1:
        per.pop("all", None)  # one camera: "all" would repeat its line
    for cam, counts in per.items():
        n = sum(counts.values())
        known = [k for k in CLASS_NAMES.values() if k in counts]  # collision, low_quality, feasible
        order = known + [k for k in counts if k not in known]
        lines.append(f"{cam}: " + ", ".join(f"{k} {100 * counts[k] / n:.1f} %" for k in order) + f" (n={n:,})")
    return "\n".join(lines)


def histogram_bars(stats: dict) -> list[tuple[str, np.ndarray, np.ndarray, np.ndarray]]:
    """[(camera, left edges, widths, counts)] of the side-by-side bars: each score bin split evenly among
    the cameras that have graphs (a camera without any gets no bar and no legend entry)."""
    hist = stats["score_histogram"]
    edges = np.asarray(hist["bin_edges"], np.float64)
    cams = [c for c in CAMERAS if np.asarray(hist.get(c, []), float).any()]
    out = []
    for i, cam in enumerate(cams):
        counts = np.asarray(hist[cam], np.float64)
        width = np.diff(edges) / len(cams)
        out.append((cam, edges[:-1] + i * width, width, counts))
    return out


def plot_score_histogram(stats: dict, out_png, title: str = "Score distribution per camera") -> None:
    """PNG of the score histogram per camera with log counts (paper fig:data_hist)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    bars = histogram_bars(stats)
    shares = class_share_text(stats)
    n_lines = len(shares.splitlines()) if shares else 0
    fig, ax = plt.subplots(figsize=(7.5, 4.2 + 0.17 * n_lines), layout="constrained")
    top = 1.0
    for cam, left, width, counts in bars:
        top = max(top, counts.max(initial=0))
        ax.bar(left, np.where(counts > 0, counts, np.nan), width=width * 0.95, align="edge",
               color=CAMERA_COLOURS.get(cam), edgecolor="black", linewidth=0.3, label=CAMERA_LABELS.get(cam, cam))
    ax.set_ylim(0.8, top * 2.5)
    ax.set_yscale("log")
    ax.set_xlim(-1.1, 1.1)
    ax.set_xlabel("grasp score (-1 collision, -0.5 low quality, 0..1 feasible)")
    ax.set_ylabel("number of grasps (log)")
    ax.set_title(title)
    if bars:
        ax.legend(loc="upper center", ncol=len(bars), frameon=False)
    if shares:
        fig.text(0.01, 0.0, shares, va="bottom", ha="left", fontsize=8, family="monospace")
        fig.get_layout_engine().set(rect=(0, 0.045 * n_lines + 0.01, 1, 1 - 0.045 * n_lines - 0.01))
    fig.savefig(out_png, dpi=120)
    plt.close(fig)
