"""TrainConfig: every number of the ensemble training stage (paper, sub:m5 "Training Details")."""

from __future__ import annotations

from dataclasses import dataclass, field

from gtg_data.loader.config import LoaderConfig
from gtg_data.model.net import GtGNetConfig


@dataclass(frozen=True, kw_only=True)
class TrainConfig:
    """Ensemble training; defaults are the paper's (500 epochs, Adam, lr 0.01, MSE, 5 models, 90/10 scene folds)."""

    epochs: int = 500  # epochs per model (paper: 500)
    ensemble: int = 5  # models in the ensemble, each with its own seed and fold (paper: five)
    lr: float = 0.01  # Adam learning rate (paper: 0.01)
    val_fraction: float = 0.1  # share of the training scenes held out per fold (paper: 10 of 100), at least one
    seed: int = 0  # base seed; member i uses seed + 1000 * i for weights, sampling and its fold rotation
    device: str = "auto"  # "auto" (CUDA when present), "cpu" or "cuda"
    num_workers: int = 0  # DataLoader worker processes for the training stream (0: in-process)
    parallel: int = 1  # members trained at once, one process each pinned to its own share of the cores
    # torch.distributed backend under torchrun (one member over all ranks): "auto" = nccl on CUDA, else gloo
    dist_backend: str = "auto"
    plot_every: int = 10  # rewrite the loss-curve PNG every this many epochs (and at the end)
    # validation set the best epoch is selected on: "natural" = every graph of the member's held-out scenes,
    # in their natural class mix (paper: "lowest MSE on its validation set"); "rebalanced" = drawn like the
    # training set (all feasible + num_collision + num_low_quality). Both MSEs are logged every epoch.
    select_on: str = "natural"
    loader: LoaderConfig = field(default_factory=LoaderConfig)  # rebalanced sampling (paper: every 10 epochs, 50k/50k)
    model: GtGNetConfig = field(default_factory=GtGNetConfig)  # architecture (paper, sub:m3)

    def __post_init__(self):
        if self.epochs < 1 or self.ensemble < 1:
            raise ValueError(f"TrainConfig: epochs and ensemble must be >= 1, got {self.epochs}, {self.ensemble}")
        if not self.lr > 0:
            raise ValueError(f"TrainConfig.lr must be > 0, got {self.lr}")
        if not 0 < self.val_fraction < 1:
            raise ValueError(f"TrainConfig.val_fraction must be in (0, 1), got {self.val_fraction}")
        if self.device not in ("auto", "cpu", "cuda") and not str(self.device).startswith("cuda:"):
            raise ValueError(f"TrainConfig.device must be auto, cpu or cuda[:N], got {self.device!r}")
        if self.select_on not in ("natural", "rebalanced"):
            raise ValueError(f"TrainConfig.select_on must be 'natural' or 'rebalanced', got {self.select_on!r}")
        if self.dist_backend not in ("auto", "gloo", "nccl"):
            raise ValueError(f"TrainConfig.dist_backend must be auto, gloo or nccl, got {self.dist_backend!r}")
        if self.parallel < 1:
            raise ValueError(f"TrainConfig.parallel must be >= 1, got {self.parallel}")
        if self.num_workers < 0 or self.plot_every < 1:
            raise ValueError("TrainConfig.num_workers must be >= 0 and plot_every >= 1")
