"""Predictor: a training run loaded once, for a process that scores many frames (a robot, the cell, replay).

    p = Predictor("runs/ensemble", members=None, device="auto", threads=None)
    grasps, points = p.predict_depth(depth_m, K, mask)    # dual-cloud GPG + NMS -> graphs -> ensemble mean
    grasps, points = p.predict_cloud(points)              # GPG on a bare cloud (no inpainted second cloud)
    scores = p.score(points, grasps)                      # given candidates

It holds the run's ensemble in its scoring form (gtg_data.model.scorer: chosen by measurement, cached),
the pipeline recipe the run's store was built with (candidates and graphs exactly as in training), the
run's inside_only setting and the thread settings, so each call does only the per-frame work.

On the CPU in the flat form (the default there) it loads the run's scoring export (gtg_data.model.export;
created from the checkpoints at the first load when missing or stale) and never imports torch; the torch
Ensemble (`.ensemble`) is loaded only when asked for, or for the fused and plain forms and a GPU.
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
        from gtg_data.config import override
        from gtg_data.model.run import read_ensemble_json, resolve_device_name
        from gtg_data.model.scorer import GraphScorer, plan_from_env
        from gtg_data.predict.infer import trained_inside_only
        from gtg_data.predict.runner import resolve_pipeline_config
        from gtg_data.threads import get_threads, set_threads

        if threads is not None:
            if threads < 1:
                raise ValueError(f"threads must be >= 1, got {threads}")
            set_threads(int(threads))  # numba's kernels, NumPy's BLAS and (when loaded) torch alike
        self.threads = get_threads()
        self.run = Path(run)
        self.members = None if members is None else [int(i) for i in members]
        device = resolve_device_name(device if device != "auto" else config.device)
        self.ensemble_json = read_ensemble_json(self.run)
        self.config = dataclasses.replace(config, inside_only=config.inside_only or trained_inside_only(self.ensemble_json))
        self.pipeline_config = override(resolve_pipeline_config(recipe, ensemble_json=self.ensemble_json),
                                        {"candidates.gpg.sample_on": sample_on})
        self._ensemble = None
        forced = plan_from_env()
        torch_free = (device == "cpu" and self.config.scoring in ("auto", "flat")
                      and (forced is None or forced.form == "flat" or self.config.scoring == "flat"))
        if torch_free:
            from gtg_data.model.export import load_scoring_weights

            weights = load_scoring_weights(self.run, ensemble_json=self.ensemble_json, members=self.members)
            self.device = "cpu"
            self.scorer = GraphScorer(weights, device="cpu", form=self.config.scoring, batch_size=self.config.batch_size)
        else:
            from gtg_data.model.run import resolve_device

            self.device = resolve_device(device)
            self.scorer = GraphScorer(self.ensemble, device=self.device, form=self.config.scoring,
                                      batch_size=self.config.batch_size)

    @property
    def ensemble(self):
        """The run's torch Ensemble (loaded from the checkpoints on first access; the flat form does not need it)."""
        if self._ensemble is None:
            from gtg_data.model.run import load_trained_ensemble

            self._ensemble = load_trained_ensemble(self.run, map_location=self.device, members=self.members).to(self.device)
        return self._ensemble

    @property
    def num_members(self) -> int:
        return self.scorer.num_members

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
