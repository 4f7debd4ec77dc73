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
    def score_batches(self, batches, *, device: str | torch.device = "cpu") -> torch.Tensor:
        """Ensemble scores of an iterable of dense batches (dicts with x, nbr, mask), concatenated, on CPU.

        A non-finite score is a GtgDataError naming the member that produced it (`sources`: the members'
        checkpoint paths, when loaded from files), never NaN rows in the output."""
        self.eval()
        out = []
        for b in batches:
            per = self.members(b["x"].to(device), b["nbr"].to(device), b["mask"].to(device))
            bad = ~torch.isfinite(per)
            if bad.any():
                self._refuse(int(bad.any(dim=1).nonzero()[0, 0]), int(bad.sum()))
            out.append(per.mean(dim=0).cpu())
        return torch.cat(out) if out else torch.zeros(0)

    def _refuse(self, member: int, count: int):
        from gtg_data.errors import GtgDataError

        sources = getattr(self, "sources", None) or []
        name = f"member {member}" + (f" ({sources[member]})" if member < len(sources) else "")
        raise GtgDataError(f"{name} of the ensemble gave {count} non-finite score(s); its weights or the "
                           "input are broken, no scores are written")
