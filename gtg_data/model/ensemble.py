"""Ensemble of GtGNet scorers: the final score is the mean of the members (paper, alg:prediction_pipeline)."""

from __future__ import annotations

import torch
from torch import nn

from gtg_data.model.net import GtGNet


class Ensemble(nn.Module):
    """Mean of several GtGNet models; forward(x, nbr, mask) -> (B,), members(...) -> (M, B)."""

    def __init__(self, models: list[GtGNet]):
        super().__init__()
        if not models:
            raise ValueError("an ensemble needs at least one model")
        self.models = nn.ModuleList(models)

    def members(self, x: torch.Tensor, nbr: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        return torch.stack([m(x, nbr, mask) for m in self.models])

    def forward(self, x: torch.Tensor, nbr: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        return self.members(x, nbr, mask).mean(dim=0)

    def num_parameters(self) -> int:
        return sum(m.num_parameters() for m in self.models)

    @torch.no_grad()
    def score_batches(self, batches, device: str | torch.device = "cpu") -> torch.Tensor:
        """Ensemble scores of an iterable of dense batches (dicts with x, nbr, mask), concatenated, on CPU."""
        self.eval()
        out = [self(b["x"].to(device), b["nbr"].to(device), b["mask"].to(device)).cpu() for b in batches]
        return torch.cat(out) if out else torch.zeros(0)
