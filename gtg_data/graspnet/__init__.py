"""GraspNet-1Billion reader (graspnet.md §a): GraspNetRoot -> Scene -> Camera -> Frame, plus the view maths."""

from gtg_data.graspnet.approach_views import (
    GOLDEN_PHI,
    NUM_ANGLES,
    NUM_DEPTHS,
    NUM_VIEWS,
    dense_to_grasps,
    fibonacci_views,
    label_angles,
    label_depths,
    viewpoint_to_matrix,
)
from gtg_data.graspnet.constants import (
    CAMERA_INTRINSICS,
    CAMERAS,
    FACTOR_DEPTH,
    IMAGE_SIZE,
    NUM_FRAMES,
    NUM_SCENES,
    SPLITS,
    intrinsic_matrix,
    split_scene_ids,
)
from gtg_data.graspnet.frame import Frame, FramePaths, PointCloud, baseline_workspace_mask
from gtg_data.graspnet.models import GraspLabel, ObjectModel
from gtg_data.graspnet.root import Camera, GraspNetRoot, Scene, load_frame_dir

__all__ = [
    "CAMERAS", "CAMERA_INTRINSICS", "FACTOR_DEPTH", "IMAGE_SIZE", "NUM_FRAMES", "NUM_SCENES", "SPLITS",
    "intrinsic_matrix", "split_scene_ids",
    "Frame", "FramePaths", "PointCloud", "baseline_workspace_mask",
    "GraspLabel", "ObjectModel",
    "Camera", "GraspNetRoot", "Scene", "load_frame_dir",
    "GOLDEN_PHI", "NUM_ANGLES", "NUM_DEPTHS", "NUM_VIEWS",
    "dense_to_grasps", "fibonacci_views", "label_angles", "label_depths", "viewpoint_to_matrix",
]
