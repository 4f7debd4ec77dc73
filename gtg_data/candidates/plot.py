"""PNG preview of a cloud and a sample of grasp candidates (matplotlib, Agg backend).

Two orthographic views of the camera frame (top: x-y image plane, side: x-z); each grasp is drawn as
GraspNet's gripper outline: fingers from x = -0.02 to x = depth at y = +-width/2, and a 2 cm stick
behind the palm, in its rotation's x-y plane.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gtg_data.grasp import GraspArray

DEPTH_BASE = 0.02  # GraspNet evaluator: the palm sits 2 cm behind the grasp point
STICK = 0.02  # approach stick drawn behind the palm (display only)


def gripper_outlines(grasps: GraspArray) -> np.ndarray:
    """(N, 6, 3) polyline per grasp: left tip, left base, right base, right tip, then base centre, stick end."""
    w = grasps.widths.astype(np.float64)
    d = grasps.depths.astype(np.float64)
    n = len(grasps)
    local = np.zeros((n, 6, 3))
    local[:, 0, :2] = np.c_[d, -w / 2]
    local[:, 1, :2] = np.c_[np.full(n, -DEPTH_BASE), -w / 2]
    local[:, 2, :2] = np.c_[np.full(n, -DEPTH_BASE), w / 2]
    local[:, 3, :2] = np.c_[d, w / 2]
    local[:, 4, 0] = -DEPTH_BASE
    local[:, 5, 0] = -DEPTH_BASE - STICK
    R = grasps.rotations.astype(np.float64)
    return np.einsum("nij,nkj->nki", R, local) + grasps.translations.astype(np.float64)[:, None]


def plot_candidates(points: np.ndarray, grasps: GraspArray, path: str | Path, max_grasps: int = 80,
                    max_points: int = 30000, seed: int = 0, title: str = "") -> Path:
    """Write a PNG with the cloud (subsampled) and up to `max_grasps` randomly chosen grasps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rng = np.random.default_rng(seed)
    pts = np.asarray(points, np.float64).reshape(-1, 3)
    if len(pts) > max_points:
        pts = pts[rng.choice(len(pts), max_points, replace=False)]
    sel = rng.choice(len(grasps), min(max_grasps, len(grasps)), replace=False) if len(grasps) else []
    lines = gripper_outlines(grasps[np.asarray(sel, np.int64)]) if len(sel) else np.zeros((0, 6, 3))
    fig, axes = plt.subplots(1, 2, figsize=(12, 6))
    for ax, (i, j), name in ((axes[0], (0, 1), "top view (x right, y down)"), (axes[1], (0, 2), "side view (x, z)")):
        if len(pts):
            ax.scatter(pts[:, i], pts[:, j], c=pts[:, 2], s=0.3, cmap="viridis", linewidths=0)
        for ln in lines:
            ax.plot(ln[:4, i], ln[:4, j], "r-", lw=0.8)
            ax.plot(ln[4:, i], ln[4:, j], "r-", lw=0.8)
        ax.set_aspect("equal")
        ax.invert_yaxis()
        ax.set_title(name)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]" if j == 1 else "z [m]")
    fig.suptitle(title or f"{len(grasps)} candidates ({len(sel)} shown)")
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
