"""GraspNet frames (gtg_data.graspnet Frame objects) as a capture source."""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from gtg_data.capture.base import Capture, CaptureSource


def capture_from_frame(frame, *, camera_to_base: np.ndarray | None = None, index: int = 0) -> Capture:
    """One Capture from a gtg_data.graspnet Frame (depth m, rgb, K; label when present).

    camera_to_base defaults to the frame's table pose (T_table<-cam), i.e. the table frame as "base".
    """
    T = camera_to_base
    if T is None:
        T = getattr(frame, "camera_pose_table", None)
    label = np.asarray(frame.label, np.int32) if getattr(frame, "has_label", False) else None
    camera = getattr(frame, "camera", "kinect")
    return Capture(depth=np.asarray(frame.depth, np.float32), rgb=getattr(frame, "rgb", None),
                   intrinsics=np.asarray(frame.intrinsics, np.float64), timestamp_ns=int(index) * 33_333_333,
                   frame_id=f"{camera}_depth_optical_frame", camera_to_base=T, index=index, label=label)


class GraspNetFrameSource(CaptureSource):
    """Yields the given frames in order, then stops."""

    def __init__(self, frames: Iterable, *, camera_to_base: np.ndarray | None = None):
        self._frames = iter(frames)
        self.camera_to_base = camera_to_base
        self._count = 0

    def capture(self) -> Capture:
        frame = next(self._frames)  # StopIteration ends iteration
        cap = capture_from_frame(frame, camera_to_base=self.camera_to_base, index=self._count)
        self._count += 1
        return cap
