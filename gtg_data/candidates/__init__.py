"""Grasp candidate generation: cloud preparation, GPG (7-DoF), depth inpainting, dual-cloud NMS, 4-DoF top-down.

See docs/candidates.md. Every function works on plain arrays and small config dataclasses.
"""

from gtg_data.candidates.candidate_set import PROVENANCE_DTYPES, SOURCE_INPAINTED, SOURCE_RAW, CandidateSet
from gtg_data.candidates.cloud import CloudConfig, PreparedCloud, cloud_from_depth, prepare_cloud
from gtg_data.candidates.dual import DualCloudConfig, dual_cloud_candidates
from gtg_data.candidates.gpg import GPGConfig, generate_gpg
from gtg_data.candidates.inpaint import InpaintConfig, inpaint_depth
from gtg_data.candidates.nms import grasp_nms, grasp_nms_reference
from gtg_data.candidates.topdown import TopDownConfig, generate_topdown, table_frame_from_plane

__all__ = [
    "PROVENANCE_DTYPES", "SOURCE_INPAINTED", "SOURCE_RAW", "CandidateSet",
    "CloudConfig", "PreparedCloud", "cloud_from_depth", "prepare_cloud",
    "DualCloudConfig", "dual_cloud_candidates",
    "GPGConfig", "generate_gpg",
    "InpaintConfig", "inpaint_depth",
    "grasp_nms", "grasp_nms_reference",
    "TopDownConfig", "generate_topdown", "table_frame_from_plane",
]
