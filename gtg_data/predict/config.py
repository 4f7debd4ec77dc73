"""PredictConfig: inference settings (batched ensemble scoring, outputs)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, kw_only=True)
class PredictConfig:
    """Inference; the candidate and graph settings come from the pipeline recipe (PipelineConfig)."""

    # scoring form: auto (the fastest on this device, measured once and cached: gtg_data.model.scorer) |
    # flat (CPU kernels) | fused (members stacked; GPU) | plain (the Ensemble itself); same scores
    scoring: str = "auto"
    # graphs per scoring batch (memory/speed only); None: the measured best for the form
    batch_size: int | None = None
    seed: int = 0  # base seed of the candidate sampling (per frame: seed, scene, camera, frame as the pipeline)
    device: str = "auto"  # auto (CUDA when present) | cpu | cuda
    inside_only: bool = False  # score graphs with outside nodes dropped (for models trained that way: ablation)
    plot_top: int = 30  # grasps drawn in the PNG of the top predictions (0: no plot)
    max_nodes: int = 140  # dense node slots (70 + 70, paper subsec:m2)

    def __post_init__(self):
        if (self.batch_size is not None and self.batch_size < 1) or self.max_nodes < 1 or self.plot_top < 0:
            raise ValueError("PredictConfig: batch_size and max_nodes must be >= 1, plot_top >= 0")
        if self.scoring not in ("auto", "flat", "fused", "plain"):
            raise ValueError(f"PredictConfig.scoring {self.scoring!r} is not auto, flat, fused or plain")
