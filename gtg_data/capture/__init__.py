"""Depth capture for the 4-DoF cell: real Kinect v1 (freenect), simulated Kinect v1, GraspNet frames;
and the paper's cloud processing (base frame, weighted kNN denoising, 2 mm voxels)."""

from gtg_data.capture.base import Capture, CaptureSource
from gtg_data.capture.cloud import (
    Calibration,
    CloudProcessConfig,
    load_calibration,
    process_capture,
    save_calibration,
    weighted_knn_denoise,
)
from gtg_data.capture.freenect_source import FreenectKinect
from gtg_data.capture.graspnet_source import GraspNetFrameSource, capture_from_frame
from gtg_data.capture.kinect import (
    BURRUS_DISPARITY,
    DisparityModel,
    KinectV1Config,
    apply_kinect_noise,
    depth_sigma,
    raw_to_metres,
)
from gtg_data.capture.simulated import SimulatedKinect, look_at, render_depth
from gtg_data.errors import CameraError

__all__ = [
    "CameraError", "Capture", "CaptureSource", "Calibration", "CloudProcessConfig", "load_calibration",
    "process_capture", "save_calibration", "weighted_knn_denoise", "FreenectKinect", "GraspNetFrameSource",
    "capture_from_frame", "BURRUS_DISPARITY", "DisparityModel", "KinectV1Config", "apply_kinect_noise",
    "depth_sigma", "raw_to_metres", "SimulatedKinect", "look_at", "render_depth",
]
