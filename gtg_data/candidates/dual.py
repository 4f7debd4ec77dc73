"""Dual-cloud sampling (paper sub:m1): GPG on the raw and on the inpainted cloud, merged, then NMS.

Merge order: raw-cloud candidates first, then inpainted ones, each in sample draw order then
orientation. All candidates are unscored (score 0), so the stable NMS sort keeps this order and a
raw candidate wins over an inpainted near-duplicate.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from gtg_data.candidates.candidate_set import SOURCE_INPAINTED, SOURCE_RAW, CandidateSet
from gtg_data.candidates.cloud import CloudConfig, cloud_from_depth, prepare_cloud
from gtg_data.candidates.gpg import GPG_EXTRA, GPGConfig, generate_gpg
from gtg_data.candidates.inpaint import InpaintConfig, inpaint_depth
from gtg_data.candidates.nms import grasp_nms
from gtg_data.timing import NULL_TIMER

log = logging.getLogger(__name__)


@dataclass(frozen=True, kw_only=True)
class DualCloudConfig:
    """Dual-cloud candidate generation; NMS thresholds from the paper (5 mm, 1 deg)."""

    cloud: CloudConfig = field(default_factory=CloudConfig)
    gpg: GPGConfig = field(default_factory=GPGConfig)
    inpaint: InpaintConfig = field(default_factory=InpaintConfig)
    use_inpainted: bool = True  # False: GPG on the raw cloud only (no inpainting, no merge)
    nms_translation: float = 0.005  # paper: delta pos = 5 mm
    nms_rotation_deg: float = 1.0  # paper: delta angle = 1 deg

    def __post_init__(self):
        if not (np.isfinite(self.nms_translation) and self.nms_translation >= 0):
            raise ValueError(f"DualCloudConfig.nms_translation must be >= 0, got {self.nms_translation}")
        if not (np.isfinite(self.nms_rotation_deg) and 0 <= self.nms_rotation_deg <= 180):
            raise ValueError(f"DualCloudConfig.nms_rotation_deg must be in [0, 180], got {self.nms_rotation_deg}")


def _gpg(cloud, config: DualCloudConfig, rng, source, K, workspace_mask, table_pose):
    """GPG on one prepared cloud, its samples drawn where config.gpg.sample_on says (candidates/sampling.py)."""
    return generate_gpg(cloud, config.gpg, seed=rng, source=source, table_pose=table_pose, K=K,
                        workspace_mask=workspace_mask)


def dual_cloud_candidates(depth_m: np.ndarray, K: np.ndarray, workspace_mask: np.ndarray | None, *,
                          config: DualCloudConfig = DualCloudConfig(), seed=0,
                          table_pose: np.ndarray | None = None, timer=NULL_TIMER) -> CandidateSet:
    """Candidates of one depth frame: GPG(raw) + GPG(inpainted), NMS-merged; provenance `source` 0/1.

    The two GPG runs draw their samples from independent streams spawned from `seed`. `table_pose`
    (T_table<-camera) is used by sample_on = "objects" (else the table plane is fitted). `timer`
    (gtg_data.timing.StageTimer) records the cloud preparation, inpainting, GPG and NMS stages.
    """
    depth = np.asarray(depth_m)
    if depth.ndim != 2:
        raise ValueError(f"depth must be a 2-D image, got shape {depth.shape}")
    if workspace_mask is not None and np.shape(workspace_mask) != depth.shape:
        raise ValueError(f"workspace_mask shape {np.shape(workspace_mask)} does not match depth shape {depth.shape}")
    if not np.any(np.isfinite(depth) & (depth > 0)):
        log.warning("dual_cloud_candidates: depth has no valid pixel; no candidates")
        return CandidateSet.empty(GPG_EXTRA)
    rng_raw, rng_inp = (np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(2))
    with timer.stage("cloud + normals"):
        raw = prepare_cloud(cloud_from_depth(depth, K, workspace_mask), config.cloud)
    with timer.stage("gpg"):
        sets = [_gpg(raw, config, rng_raw, SOURCE_RAW, K, workspace_mask, table_pose)]
    if config.use_inpainted:
        with timer.stage("inpaint"):
            filled, filled_mask = inpaint_depth(depth, workspace_mask, config.inpaint)
        if filled_mask.any():
            with timer.stage("cloud + normals"):
                inp = prepare_cloud(cloud_from_depth(filled, K, workspace_mask), config.cloud, like=raw)
            with timer.stage("gpg"):
                sets.append(_gpg(inp, config, rng_inp, SOURCE_INPAINTED, K, workspace_mask, table_pose))
        else:
            log.info("dual_cloud_candidates: no missing depth inside the workspace; inpainted cloud = raw cloud")
    merged = CandidateSet.concat(sets)
    if len(sets) == 1 or len(merged) == 0:
        return merged
    with timer.stage("nms"):
        keep = grasp_nms(merged.grasps, config.nms_translation, np.deg2rad(config.nms_rotation_deg))
    log.debug("dual_cloud_candidates: %d raw + %d inpainted -> %d after NMS", len(sets[0]),
              len(merged) - len(sets[0]), len(keep))
    return merged.take(keep)
