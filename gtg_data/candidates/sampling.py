"""Where GPG draws its samples: the whole cloud (paper sub:m1) or only the objects (`sample_on = "objects"`).

"objects" keeps the points more than `object_min_height` above the dominant table plane and, for depth
frames, at least `border_margin_px` pixels inside the workspace mask, so that candidates are not spent on the
table and along the workspace crop edge. The plane is the frame's table pose when known, else Open3D's RANSAC
`segment_plane` (gtg_data.candidates.topdown.table_frame_from_plane). A bare point cloud (no depth image,
so no workspace mask and no camera matrix) gets the plane test only. Only the samples are restricted:
the hand search and its collision tests still see the whole cloud.

`gpg_samples` is the one place that decides: generate_gpg draws its samples through it, so every caller
(the pipeline, dual_cloud_candidates, `gtg-data candidates`, `gtg-data predict --cloud`) honours
`[candidates.gpg] sample_on`.
"""

from __future__ import annotations

import logging

import numpy as np

log = logging.getLogger(__name__)

SAMPLE_ON = ("cloud", "objects")


def object_point_mask(points: np.ndarray, *, table_pose: np.ndarray | None = None, K: np.ndarray | None = None,
                      workspace_mask: np.ndarray | None = None, min_height: float = 0.01,
                      border_margin_px: int = 15, seed: int = 0) -> np.ndarray:
    """(N,) bool: camera-frame points off the table plane (height > min_height) and, when K and the workspace
    mask are given, at least border_margin_px inside the mask. `table_pose` is T_table<-camera."""
    import cv2

    from gtg_data.candidates.topdown import table_frame_from_plane

    pts = np.asarray(points, np.float64).reshape(-1, 3)
    if len(pts) == 0:
        return np.zeros(0, bool)
    T = table_pose if table_pose is not None else table_frame_from_plane(pts, seed=seed)
    T = np.asarray(T, np.float64)
    height = pts @ T[2, :3] + T[2, 3]
    keep = height > min_height
    if K is not None and workspace_mask is not None and border_margin_px > 0:
        m = np.asarray(workspace_mask).astype(np.uint8)
        inner = cv2.distanceTransform(np.pad(m, 1), cv2.DIST_L2, 3)[1:-1, 1:-1] >= border_margin_px
        z = np.where(pts[:, 2] > 1e-6, pts[:, 2], np.nan)
        with np.errstate(invalid="ignore"):
            u = np.rint(K[0, 0] * pts[:, 0] / z + K[0, 2])
            v = np.rint(K[1, 1] * pts[:, 1] / z + K[1, 2])
        H, W = inner.shape
        ok = np.isfinite(u) & np.isfinite(v) & (u >= 0) & (u < W) & (v >= 0) & (v < H)
        inside = np.zeros(len(pts), bool)
        inside[ok] = inner[v[ok].astype(np.int64), u[ok].astype(np.int64)]
        keep &= inside
    return keep


def gpg_samples(points: np.ndarray, config, rng: np.random.Generator, *, table_pose: np.ndarray | None = None,
                K: np.ndarray | None = None, workspace_mask: np.ndarray | None = None) -> np.ndarray:
    """Indices of GPG's samples on `points` where `config.sample_on` (a GPGConfig) says: config.num_samples
    drawn uniformly without replacement from every point ("cloud") or from object_point_mask ("objects",
    with the frame's table pose, camera matrix and workspace mask when known)."""
    n = len(points)
    if config.sample_on == "cloud":
        return draw_samples(n, config.num_samples, rng)
    allowed = object_point_mask(points, table_pose=table_pose, K=K, workspace_mask=workspace_mask,
                                min_height=config.object_min_height, border_margin_px=config.border_margin_px)
    if not allowed.any():
        log.warning("sample_on='objects': no point off the table%s; no candidates",
                    " and inside the workspace" if workspace_mask is not None else "")
    return draw_samples(n, config.num_samples, rng, allowed=allowed)


def draw_samples(n_points: int, num_samples: int, rng: np.random.Generator, *, allowed: np.ndarray | None = None):
    """GPG's uniform draw without replacement, over all points or only over the `allowed` ones."""
    if allowed is None:
        return rng.choice(n_points, size=min(int(num_samples), n_points), replace=False)
    idx = np.flatnonzero(allowed)
    return idx[rng.choice(len(idx), size=min(int(num_samples), len(idx)), replace=False)]
