"""Inference: dual-cloud GPG + NMS -> graphs -> ensemble mean -> graspnet-baseline dump files + PNG."""

from gtg_data.predict.config import PredictConfig
from gtg_data.predict.infer import (
    cloud_candidates,
    graph_scorer,
    load_cloud_file,
    plot_top_grasps,
    predict_candidates,
    predict_cloud,
    predict_depth,
    predict_frame,
    score_candidates,
    score_graphs,
    trained_inside_only,
    write_dump,
)
from gtg_data.predict.predictor import Predictor
from gtg_data.predict.runner import predict_frames, resolve_pipeline_config

__all__ = ["PredictConfig", "cloud_candidates", "Predictor", "graph_scorer", "score_graphs", "score_candidates", "trained_inside_only", "predict_candidates", "predict_depth", "predict_frame", "predict_cloud",
           "write_dump", "load_cloud_file", "plot_top_grasps", "predict_frames", "resolve_pipeline_config"]
