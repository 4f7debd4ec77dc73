"""A real Kinect v1 through the libfreenect Python bindings (`freenect`, optional extra `kinect`)."""

from __future__ import annotations

import importlib
import time

import numpy as np

from gtg_data.capture.base import Capture, CaptureSource
from gtg_data.capture.kinect import BURRUS_DISPARITY, DisparityModel, KinectV1Config, raw_to_metres
from gtg_data.errors import CameraError


def _import_freenect():
    try:
        return importlib.import_module("freenect")
    except ImportError as exc:
        raise CameraError(
            "the real Kinect v1 source needs the 'freenect' Python package (libfreenect bindings); "
            "install it with `pip install gtg-data[kinect]` (needs libfreenect from your system)"
        ) from exc


class FreenectKinect(CaptureSource):
    """Kinect v1 depth (11-bit raw -> metres, Burrus fit, robot.md §1) and RGB via freenect's sync API.

    Intrinsics default to KinectV1Config's; pass a per-device calibration (K) when you have one.
    The depth image is the IR camera's (not registered to RGB); RGB is returned for display/logging.
    """

    frame_id = "kinect_depth_optical_frame"

    def __init__(self, device_index: int = 0, *, intrinsics: np.ndarray | None = None,
                 camera_to_base: np.ndarray | None = None, disparity: DisparityModel = BURRUS_DISPARITY,
                 near_m: float = 0.5, far_m: float = 4.5, with_rgb: bool = True, module=None):
        self._fn = module if module is not None else _import_freenect()
        self.device_index = int(device_index)
        self.intrinsics = KinectV1Config().intrinsics if intrinsics is None else np.asarray(intrinsics, np.float64)
        self.camera_to_base = camera_to_base
        self.disparity = disparity
        self.near_m, self.far_m = near_m, far_m
        self.with_rgb = with_rgb
        self._count = 0

    def capture(self) -> Capture:
        got = self._fn.sync_get_depth(self.device_index, self._fn.DEPTH_11BIT)
        if got is None:
            raise CameraError(f"Kinect v1 #{self.device_index} could not be opened by freenect "
                              "(is it plugged in, powered, and not used by another process?)")
        raw, _ts = got
        rgb = None
        if self.with_rgb:
            video = self._fn.sync_get_video(self.device_index)
            if video is None:
                raise CameraError(f"Kinect v1 #{self.device_index}: freenect returned no RGB frame")
            rgb = np.asarray(video[0], np.uint8)
        depth = raw_to_metres(np.asarray(raw), model=self.disparity, near_m=self.near_m, far_m=self.far_m)
        cap = Capture(depth=depth, rgb=rgb, intrinsics=self.intrinsics, timestamp_ns=time.time_ns(),
                      frame_id=self.frame_id, camera_to_base=self.camera_to_base, index=self._count)
        self._count += 1
        return cap

    def close(self) -> None:
        stop = getattr(self._fn, "sync_stop", None)
        if stop is not None:
            stop()
