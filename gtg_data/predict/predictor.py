"""Predictor: a training run loaded once, for a process that scores many frames (a robot, the cell, replay).

    p = Predictor("runs/ensemble", members=None, device="auto", threads=None)
    grasps, points = p.predict_depth(depth_m, K, mask)    # dual-cloud GPG + NMS -> graphs -> ensemble mean
    grasps, points = p.predict_cloud(points)              # GPG on a bare cloud (no inpainted second cloud)
    scores = p.score(points, grasps)                      # given candidates

It holds the run's ensemble in its scoring form (gtg_data.model.scorer: chosen by measurement, cached),
the pipeline recipe the run's store was built with (candidates and graphs exactly as in training), the
run's inside_only setting and the thread settings, so each call does only the per-frame work.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from gtg_data.grasp import GraspArray
from gtg_data.predict.config import PredictConfig
from gtg_data.timing import NULL_TIMER


class Predictor:
    """A loaded run: predict_depth, predict_cloud, predict_frame and score, all through one GraphScorer
    (gtg_data.predict.infer's functions, the same code `gtg-data predict` runs)."""

    def __init__(self, run: str | Path, *, members=None, device: str = "auto", recipe=None,
                 config: PredictConfig = PredictConfig(), threads: int | None = None, sample_on: str | None = None):
        import torch

        from gtg_data.config import override
        from gtg_data.model.run import load_trained_ensemble, read_ensemble_json, resolve_device
        from gtg_data.model.scorer import GraphScorer
        from gtg_data.predict.infer import trained_inside_only
        from gtg_data.predict.runner import resolve_pipeline_config

        if threads is not None:
            if threads < 1:
                raise ValueError(f"threads must be >= 1, got {threads}")
            torch.set_num_threads(int(threads))
            from gtg_data.jit import set_threads

            set_threads(int(threads))
        self.threads = torch.get_num_threads()
        self.run = Path(run)
        self.device = resolve_device(device if device != "auto" else config.device)
        self.ensemble_json = read_ensemble_json(self.run)
        self.ensemble = load_trained_ensemble(self.run, map_location=self.device, members=members).to(self.device)
        self.config = dataclasses.replace(config, inside_only=config.inside_only or trained_inside_only(self.ensemble_json))
        self.pipeline_config = override(resolve_pipeline_config(recipe, ensemble_json=self.ensemble_json),
                                        {"candidates.gpg.sample_on": sample_on})
        self.scorer = GraphScorer(self.ensemble, device=self.device, form=self.config.scoring,
                                  batch_size=self.config.batch_size)

    @property
    def num_members(self) -> int:
        return len(self.ensemble.models)

    def describe(self) -> dict:
        """What scores: the run, members, scoring form and batch, device, threads."""
        return {"run": str(self.run), "members": self.num_members, "threads": self.threads,
                "inside_only": self.config.inside_only, **self.scorer.describe()}

    def score_graphs(self, csr) -> np.ndarray:
        """(N,) float32 ensemble scores of graphs (densified as in training)."""
        from gtg_data.predict.infer import score_graphs

        return score_graphs(self.scorer, csr, self.config)

    def score(self, points: np.ndarray, grasps: GraspArray, *, graph_config=None, timer=NULL_TIMER) -> np.ndarray:
        """(N,) float32 scores of candidates on a cloud in their frame: graphs (the run's recipe), then scoring."""
        from gtg_data.predict.infer import score_candidates

        return score_candidates(points, grasps, self.scorer, graph_config=graph_config or self.pipeline_config.graph,
                                config=self.config, timer=timer)

    def predict_candidates(self, points: np.ndarray, grasps: GraspArray, *, timer=NULL_TIMER) -> GraspArray:
        """Given candidates on a camera-frame cloud, (N, 17) sorted by ensemble score (column 0)."""
        from gtg_data.predict.infer import predict_candidates

        return predict_candidates(points, grasps, self.scorer, pipeline_config=self.pipeline_config, config=self.config,
                                  timer=timer)

    def predict_depth(self, depth_m: np.ndarray, K: np.ndarray, mask=None, *, seed: int | None = None,
                      timer=NULL_TIMER) -> tuple[GraspArray, np.ndarray]:
        """Dual-cloud candidates of a metric depth image (mask: workspace pixels, None = every valid pixel),
        scored; returns (sorted GraspArray, the graph cloud)."""
        from gtg_data.predict.infer import predict_depth

        return predict_depth(depth_m, K, mask, ensemble=self.scorer, pipeline_config=self.pipeline_config, config=self.config,
                             seed=seed, timer=timer)

    def predict_cloud(self, points: np.ndarray, *, seed: int | None = None,
                      timer=NULL_TIMER) -> tuple[GraspArray, np.ndarray]:
        """A bare camera-frame cloud (P, 3): GPG on it (no depth image, so no inpainted cloud), scored."""
        from gtg_data.predict.infer import predict_cloud

        config = self.config if seed is None else dataclasses.replace(self.config, seed=int(seed))
        return predict_cloud(points, self.scorer, self.pipeline_config, config=config, timer=timer)

    def predict_frame(self, frame, *, timer=NULL_TIMER) -> tuple[GraspArray, np.ndarray]:
        """A dataset Frame through the pipeline's own stages (its unit seed); (sorted GraspArray, graph cloud)."""
        from gtg_data.predict.infer import predict_frame

        return predict_frame(frame, self.scorer, self.pipeline_config, config=self.config, timer=timer)
