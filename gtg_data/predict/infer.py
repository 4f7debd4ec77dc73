"""Inference: candidates (dual-cloud GPG + NMS) -> graphs -> ensemble mean -> grasps sorted by score.

The candidate and graph stages are the dataset pipeline's own (gtg_data.pipeline.stages), so a model sees
at inference exactly the kind of graphs it was trained on.
"""

from __future__ import annotations

import logging
import warnings
from pathlib import Path

import numpy as np

from gtg_data.grasp import GraspArray
from gtg_data.open3d_import import load_open3d
from gtg_data.predict.config import PredictConfig
from gtg_data.timing import NULL_TIMER

log = logging.getLogger(__name__)


def graph_scorer(ensemble, config: PredictConfig = PredictConfig(), *, device=None):
    """The GraphScorer that scores with `ensemble` (returned as is when it already is one; a Predictor gives
    its own): the form and batch size of config, else the measured best for the device."""
    from gtg_data.model.scorer import GraphScorer

    if isinstance(ensemble, GraphScorer):
        return ensemble
    if hasattr(ensemble, "scorer") and isinstance(ensemble.scorer, GraphScorer):
        return ensemble.scorer
    import sys

    fused = sys.modules.get("gtg_data.model.fused")  # a FusedEnsemble exists only once that module is loaded
    if fused is not None and isinstance(ensemble, fused.FusedEnsemble):
        raise TypeError("score with the Ensemble (or a GraphScorer); the scorer chooses the fused form itself")
    return GraphScorer(ensemble, device=device, form=config.scoring, batch_size=config.batch_size)


def score_graphs(ensemble, csr, config: PredictConfig = PredictConfig(), *, device=None) -> np.ndarray:
    """Ensemble mean score of every graph of `csr` (batched), float32 (N,).

    The one scoring path of the project: `gtg-data predict`, the Predictor, the cell's EnsembleScorer, replay
    and the ablation all score graphs here, densified as in training (inside_only drops the outside nodes).
    `ensemble`: an Ensemble, or the GraphScorer prepared from one (graph_scorer; keeps it across calls).
    """
    return graph_scorer(ensemble, config, device=device).score(csr, inside_only=config.inside_only,
                                                        max_nodes=config.max_nodes)


def score_candidates(points: np.ndarray, grasps: GraspArray, ensemble, *, graph_config,
                     config: PredictConfig = PredictConfig(), device=None, timer=NULL_TIMER) -> np.ndarray:
    """(N,) float32 ensemble scores of candidates on a cloud in the candidates' frame: graphs, then score_graphs."""
    from gtg_data.graphs import build_graphs

    if len(grasps) == 0:
        return np.zeros(0, np.float32)
    with timer.stage("graphs"):
        csr = build_graphs(np.asarray(points, np.float32), grasps, config=graph_config)
    with timer.stage("scoring"):
        return score_graphs(ensemble, csr, config, device=device)


def trained_inside_only(ensemble_json: dict | None) -> bool:
    """Whether a training run's models were trained on inside-only graphs (its loader setting)."""
    return bool(((ensemble_json or {}).get("config") or {}).get("loader", {}).get("inside_only", False))


def sorted_with_scores(grasps: GraspArray, scores: np.ndarray) -> GraspArray:
    arr = grasps.array.copy()
    arr[:, 0] = scores
    order = np.argsort(-scores, kind="stable")
    return GraspArray(arr[order])


def predict_candidates(points: np.ndarray, grasps: GraspArray, ensemble, *, pipeline_config,
                       config: PredictConfig = PredictConfig(), device=None, timer=NULL_TIMER) -> GraspArray:
    """Score given candidates on a camera-frame cloud; (N, 17) sorted by ensemble score (column 0)."""
    if len(grasps) == 0:
        warnings.warn("no grasp candidates: the prediction is empty (0, 17)", stacklevel=2)
        return GraspArray.empty()
    scores = score_candidates(points, grasps, ensemble, graph_config=pipeline_config.graph, config=config,
                              device=device, timer=timer)
    return sorted_with_scores(grasps, scores)


def predict_depth(depth_m: np.ndarray, K: np.ndarray, workspace_mask, *, ensemble, pipeline_config,
                  config: PredictConfig = PredictConfig(), seed: int | None = None, device=None, timer=NULL_TIMER):
    """Dual-cloud candidates of a metric depth image, scored; returns (sorted GraspArray, graph cloud)."""
    from gtg_data.candidates import dual_cloud_candidates
    from gtg_data.geometry import backproject, voxel_downsample_mean

    cands = dual_cloud_candidates(depth_m, K, workspace_mask, config=pipeline_config.candidates,
                                  seed=config.seed if seed is None else seed, timer=timer)
    with timer.stage("scene cloud"):
        points, _ = backproject(depth_m, K, workspace_mask)
        if pipeline_config.load.cloud_voxel_size > 0 and len(points):
            points = voxel_downsample_mean(points, float(pipeline_config.load.cloud_voxel_size))
    return predict_candidates(points, cands.grasps, ensemble, pipeline_config=pipeline_config, config=config,
                              device=device, timer=timer), points


def predict_frame(frame, ensemble, pipeline_config, *, config: PredictConfig = PredictConfig(), device=None,
                  timer=NULL_TIMER):
    """A dataset Frame through the pipeline's own stages; returns (sorted GraspArray, graph cloud)."""
    from gtg_data.pipeline.stages import make_candidates, scene_points
    from gtg_data.pipeline.units import Unit, unit_seed

    seed = unit_seed(config.seed, Unit(int(frame.scene_id), frame.camera, int(frame.frame_id)))
    with timer.stage("candidates"):
        cands = make_candidates(frame, pipeline_config, seed)
    with timer.stage("scene cloud"):
        points = scene_points(frame, pipeline_config)
    return predict_candidates(points, cands.grasps, ensemble, pipeline_config=pipeline_config, config=config,
                              device=device, timer=timer), points


def cloud_candidates(points: np.ndarray, pipeline_config, *, seed: int = 0, timer=NULL_TIMER):
    """GPG candidates (a CandidateSet) of a bare camera-frame cloud with the recipe's [candidates] settings.

    No depth image, so no inpainted second cloud and no workspace mask: with `[candidates.gpg] sample_on =
    "objects"` the samples are the points off the fitted table plane (candidates.sampling.gpg_samples)."""
    from gtg_data.candidates import generate_gpg, prepare_cloud

    pts = np.asarray(points, np.float32)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"point cloud must be (P, 3), got shape {pts.shape}")
    with timer.stage("cloud + normals"):
        cloud = prepare_cloud(pts, pipeline_config.candidates.cloud)
    with timer.stage("gpg"):
        return generate_gpg(cloud, pipeline_config.candidates.gpg, seed=seed)


def predict_cloud(points: np.ndarray, ensemble, pipeline_config, *, config: PredictConfig = PredictConfig(),
                  device=None, timer=NULL_TIMER):
    """A bare camera-frame cloud: GPG on it (cloud_candidates: sample_on honoured), scored."""
    pts = np.asarray(points, np.float32)
    cands = cloud_candidates(pts, pipeline_config, seed=config.seed, timer=timer)
    graph_pts = pts
    if pipeline_config.load.cloud_voxel_size > 0 and len(pts):
        from gtg_data.geometry import voxel_downsample_mean

        with timer.stage("scene cloud"):
            graph_pts = voxel_downsample_mean(pts, float(pipeline_config.load.cloud_voxel_size))
    return predict_candidates(graph_pts, cands.grasps, ensemble, pipeline_config=pipeline_config, config=config,
                              device=device, timer=timer), graph_pts


def write_dump(dump, grasps: GraspArray, *, scene: int, camera: str, frame: int) -> Path:
    """DUMP/scene_XXXX/<camera>/NNNN.npy, (N, 17) float32 (graspnet-baseline layout)."""
    from gtg_data.evaluation import dump_path

    path = dump_path(dump, scene_id=scene, camera=camera, frame_id=frame)
    path.parent.mkdir(parents=True, exist_ok=True)
    arr = np.ascontiguousarray(grasps.array if len(grasps) else np.zeros((0, 17)), dtype=np.float32)
    np.save(path, arr, allow_pickle=False)
    return path


def load_cloud_file(path) -> np.ndarray:
    """(P, 3) float32 points from a .npy (no pickle) or .ply file."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"--cloud {path}: file not found")
    if path.suffix == ".npy":
        pts = np.load(path, allow_pickle=False)
    elif path.suffix == ".ply":
        o3d = load_open3d()

        pts = np.asarray(o3d.io.read_point_cloud(str(path)).points)
    else:
        raise ValueError(f"--cloud {path}: expected a .npy or .ply file")
    pts = np.asarray(pts, np.float32)
    if pts.ndim != 2 or pts.shape[1] < 3 or len(pts) == 0:
        raise ValueError(f"--cloud {path}: expected a non-empty (P, 3) array, got shape {pts.shape}")
    return pts[:, :3]


def plot_top_grasps(path, points: np.ndarray, grasps: GraspArray, *, top: int = 30, title: str = "",
                    rgb: np.ndarray | None = None, K: np.ndarray | None = None) -> None:
    """PNG of the `top` best grasps (sorted by score) on the RGB image (rgb + K) or else on the cloud, coloured
    by score over the drawn grasps' range (stated in the title and colour bar), cropped to the workspace the
    cloud `points` covers (gtg_data.candidates.plot)."""
    from gtg_data.candidates.plot import plot_grasps

    plot_grasps(path, grasps, rgb=rgb, K=K, points=points, select=np.arange(min(top, len(grasps))),
                color_by="score", values=grasps.scores if len(grasps) else np.zeros(0),
                title=title or "top grasps by ensemble score")
