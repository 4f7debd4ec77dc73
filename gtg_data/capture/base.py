"""The Capture record and the interface every depth source (real Kinect, simulator, dataset) implements."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, kw_only=True)
class Capture:
    """One depth (and optional colour) frame of a camera, with what is needed to turn it into a cloud."""

    depth: np.ndarray  # (H,W) float32 metres; 0 = no reading
    rgb: np.ndarray | None  # (H,W,3) uint8 or None
    intrinsics: np.ndarray  # (3,3) float64 pinhole K of the depth image
    timestamp_ns: int  # capture time, ns since the Unix epoch (or the session's clock)
    frame_id: str  # optical frame name (+x right, +y down, +z forward)
    camera_to_base: np.ndarray | None = None  # (4,4) T_base<-camera, when calibrated
    index: int = 0  # running number of the capture within its source/session
    label: np.ndarray | None = None  # (H,W) int32 GraspNet-style segmentation (0 bg, id+1), simulators only

    def __post_init__(self):
        d = np.asarray(self.depth)
        if d.ndim != 2:
            raise ValueError(f"Capture.depth must be (H, W), got shape {d.shape}")
        object.__setattr__(self, "depth", np.ascontiguousarray(d, dtype=np.float32))
        if self.rgb is not None:
            rgb = np.asarray(self.rgb)
            if rgb.shape != (*d.shape, 3):
                raise ValueError(f"Capture.rgb must be (H, W, 3) = {(*d.shape, 3)}, got {rgb.shape}")
            object.__setattr__(self, "rgb", np.ascontiguousarray(rgb, dtype=np.uint8))
        K = np.asarray(self.intrinsics, np.float64)
        if K.shape != (3, 3):
            raise ValueError(f"Capture.intrinsics must be (3, 3), got {K.shape}")
        object.__setattr__(self, "intrinsics", K)
        if self.camera_to_base is not None:
            T = np.asarray(self.camera_to_base, np.float64)
            if T.shape != (4, 4):
                raise ValueError(f"Capture.camera_to_base must be (4, 4), got {T.shape}")
            object.__setattr__(self, "camera_to_base", T)

    @property
    def height(self) -> int:
        return int(self.depth.shape[0])

    @property
    def width(self) -> int:
        return int(self.depth.shape[1])


class CaptureSource(ABC):
    """A camera-like source. `capture()` returns one frame; iterating yields frames until exhausted."""

    frame_id: str = "camera_depth_optical_frame"

    @abstractmethod
    def capture(self) -> Capture:
        """Grab one frame (blocking)."""

    def close(self) -> None:  # noqa: B027 - optional hook, sources without a device keep the default
        """Release the device (no-op for simulated sources)."""
        return None

    def __iter__(self) -> Iterator[Capture]:
        while True:
            try:
                yield self.capture()
            except StopIteration:
                return

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
