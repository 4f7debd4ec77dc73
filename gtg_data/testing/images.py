"""Reading a written PNG back for tests: its pixels, how much of it is drawn, and whether a colour is on it,
so a plot test checks what a person sees instead of the file's size."""

from __future__ import annotations

from pathlib import Path

import numpy as np

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def read_png(path: str | Path) -> np.ndarray:
    """(H, W, 3) float RGB in [0, 1] of the PNG at `path` (AssertionError when it is not a PNG)."""
    import matplotlib.image as mpimg

    path = Path(path)
    assert path.read_bytes()[:8] == PNG_SIGNATURE, f"{path} is not a PNG"
    img = np.asarray(mpimg.imread(path), dtype=np.float64)
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=2)
    return img[..., :3]


def ink_share(img: np.ndarray, background=(1.0, 1.0, 1.0), tol: float = 0.03) -> float:
    """Share of the pixels that differ from `background` by more than `tol` in some channel."""
    return float((np.abs(img - np.asarray(background, np.float64)).max(axis=2) > tol).mean())


def colour_pixels(img: np.ndarray, rgb, tol: float = 0.06) -> int:
    """Number of pixels within `tol` (per channel) of the colour `rgb` (floats in [0, 1], alpha ignored)."""
    return int((np.abs(img - np.asarray(rgb, np.float64)[:3]).max(axis=2) < tol).sum())


def distinct_colours(img: np.ndarray, decimals: int = 1) -> int:
    """Number of distinct colours after rounding each channel to `decimals` (a blank canvas has 1)."""
    return len(np.unique(np.round(img.reshape(-1, 3), decimals), axis=0))


def saturated(img: np.ndarray, min_chroma: float = 0.25) -> int:
    """Number of clearly coloured pixels (max - min channel above `min_chroma`): data, not black/grey/white."""
    return int(((img.max(axis=2) - img.min(axis=2)) > min_chroma).sum())
