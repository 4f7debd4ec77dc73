"""Navier-Stokes depth inpainting (Bertalmio et al. 2001, cv2.INPAINT_NS) of missing depth (robot.md §2).

Recipe (dougsm/ggcnn): pad 1 px (BORDER_DEFAULT), mask = depth == 0 or non-finite, scale to float32 in
[-1, 1] by max|depth|, inpaint, crop the padding, rescale. Only missing pixels inside the workspace
are written back; valid pixels and everything outside the workspace are returned unchanged.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

log = logging.getLogger(__name__)


@dataclass(frozen=True, kw_only=True)
class InpaintConfig:
    """Parameters of the depth inpainting."""

    radius: float = 1.0  # cv2.inpaint neighbourhood radius in px (ggcnn uses 1; 1-5 typical)
    pad: int = 1  # border padding in px (OpenCV misbehaves at image borders)
    downscale: int = 1  # inpaint at 1/downscale resolution, upsample the fill (speed on large holes)
    method: str = "ns"  # "ns" (Navier-Stokes, the paper) or "telea"

    def __post_init__(self):
        if not (np.isfinite(self.radius) and self.radius > 0):
            raise ValueError(f"InpaintConfig.radius must be > 0, got {self.radius}")
        if int(self.pad) < 0:
            raise ValueError(f"InpaintConfig.pad must be >= 0, got {self.pad}")
        if int(self.downscale) < 1:
            raise ValueError(f"InpaintConfig.downscale must be >= 1, got {self.downscale}")
        if self.method not in ("ns", "telea"):
            raise ValueError(f"InpaintConfig.method must be 'ns' or 'telea', got {self.method!r}")


def _inpaint_scaled(depth: np.ndarray, missing: np.ndarray, config: InpaintConfig) -> np.ndarray:
    import cv2

    pad = int(config.pad)
    img = np.where(missing, 0.0, depth).astype(np.float32)
    scale = float(np.abs(img).max())
    img = img / scale
    mask = missing.astype(np.uint8)
    if pad:
        img = cv2.copyMakeBorder(img, pad, pad, pad, pad, cv2.BORDER_DEFAULT)
        mask = cv2.copyMakeBorder(mask, pad, pad, pad, pad, cv2.BORDER_DEFAULT)
    flag = cv2.INPAINT_NS if config.method == "ns" else cv2.INPAINT_TELEA
    out = cv2.inpaint(img, mask, float(config.radius), flag)
    if pad:
        out = out[pad:-pad, pad:-pad]
    return out.astype(np.float64) * scale


def inpaint_depth(depth_m: np.ndarray, workspace_mask: np.ndarray | None = None,
                  config: InpaintConfig = InpaintConfig()) -> tuple[np.ndarray, np.ndarray]:
    """Fill missing depth inside the workspace. Returns (filled depth (H,W) float32, filled-pixel mask bool).

    All missing pixels take part in the inpainting (so a missing pixel outside the workspace is not
    treated as a known 0 m reading), but only those inside `workspace_mask` are written back.
    """
    depth = np.asarray(depth_m)
    if depth.ndim != 2:
        raise ValueError(f"depth must be a 2-D image, got shape {depth.shape}")
    if workspace_mask is None:
        workspace = np.ones(depth.shape, bool)
    else:
        workspace = np.asarray(workspace_mask)
        if workspace.shape != depth.shape:
            raise ValueError(f"workspace_mask shape {workspace.shape} does not match depth shape {depth.shape}")
        workspace = workspace.astype(bool)
    depth = depth.astype(np.float64)
    missing = ~np.isfinite(depth) | (depth <= 0)
    out = np.where(missing, 0.0, depth)
    target = missing & workspace
    if not target.any():
        return out.astype(np.float32), np.zeros(depth.shape, bool)
    if missing.all():
        log.warning("inpaint_depth: depth image has no valid pixel; nothing to inpaint from")
        return out.astype(np.float32), np.zeros(depth.shape, bool)
    ds = int(config.downscale)
    if ds == 1:
        fill = _inpaint_scaled(out, missing, config)
    else:
        import cv2

        h, w = depth.shape
        small_h, small_w = max(1, h // ds), max(1, w // ds)
        small = cv2.resize(out.astype(np.float32), (small_w, small_h), interpolation=cv2.INTER_NEAREST)
        small_missing = small <= 0
        if small_missing.all():
            log.warning("inpaint_depth: no valid pixel left after downscale %d", ds)
            return out.astype(np.float32), np.zeros(depth.shape, bool)
        small_fill = _inpaint_scaled(small.astype(np.float64), small_missing, config)
        fill = cv2.resize(small_fill.astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR).astype(np.float64)
    good = target & np.isfinite(fill) & (fill > 0)
    out[good] = fill[good]
    return out.astype(np.float32), good
