"""FusedEnsemble: an eval-only form of an Ensemble for fast scoring (same scores to float rounding).

At inference BatchNorm is an affine map, so it is folded into the Linear before it; the members' weights are
stacked so each layer of all members is one batched matmul (torch.baddbmm) over the shared real-node list;
SAGEConv's two linears and the element-wise block's a(h), b(h) accumulate into one output each. The graph
structure (real-node rows, neighbour rows) is computed once for all members. Scores are the mean of the
members, as Ensemble.forward; the weights are copied, so later changes to the Ensemble are not seen.
"""

from __future__ import annotations

import torch
from torch import nn

from gtg_data.model.net import flat_neighbours


def fold_bn(lin: nn.Linear, bn: nn.BatchNorm1d) -> tuple[torch.Tensor, torch.Tensor]:
    """(W (in, out), b (out,)) of bn(lin(x)) in eval mode: x @ W + b."""
    scale = bn.weight / torch.sqrt(bn.running_var + bn.eps)
    w = lin.weight.t() * scale[None, :]
    b = (lin.bias - bn.running_mean) * scale + bn.bias
    return w, b


def _linear(lin: nn.Linear) -> tuple[torch.Tensor, torch.Tensor]:
    return lin.weight.t(), (lin.bias if lin.bias is not None else torch.zeros(lin.out_features))


class FusedEnsemble(nn.Module):
    """forward(x (B,N,5), nbr (B,N,k), mask (B,N)) -> mean score (B,); members(...) -> (E, B)."""

    def __init__(self, ensemble):
        super().__init__()
        models = list(ensemble.models)
        cfg = models[0].config
        if any(m.arch() != models[0].arch() for m in models):
            raise ValueError("FusedEnsemble needs members of one architecture")
        self.relu_after_last_conv = cfg.relu_after_last_conv

        def stack(pairs):
            return (nn.Parameter(torch.stack([w for w, _ in pairs]).detach().contiguous(), requires_grad=False),
                    nn.Parameter(torch.stack([b for _, b in pairs])[:, None, :].detach().contiguous(),
                                 requires_grad=False))

        with torch.no_grad():
            self.enc = nn.ParameterList()
            for i in range(len(models[0].enc_lin)):
                self.enc.extend(stack([fold_bn(m.enc_lin[i], m.enc_bn[i]) for m in models]))
            self.conv = nn.ParameterList()
            for i in range(len(models[0].convs)):
                wl = stack([_linear(m.convs[i].lin_l) for m in models])
                wr = stack([_linear(m.convs[i].lin_r) for m in models])
                self.conv.extend([wl[0], wl[1], wr[0]])
            # element-wise block: one matmul gives [a(h), b(h)]
            self.ew = nn.ParameterList(stack([
                (torch.cat([m.ew_a.weight.t(), m.ew_b.weight.t()], 1), torch.cat([m.ew_a.bias, m.ew_b.bias]))
                for m in models]))
            self.pred = nn.ParameterList()
            for i in range(len(models[0].pred_lin)):
                self.pred.extend(stack([fold_bn(m.pred_lin[i], m.pred_bn[i]) for m in models]))
            self.out = nn.ParameterList(stack([_linear(m.pred_out) for m in models]))
        self.num_members = len(models)
        self.hidden = cfg.hidden
        self.eval()

    @staticmethod
    def _aggregate_max(h: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
        """max over each node's neighbour rows: h (E, M, C), idx (M, k) -> (E, M, C)."""
        best = h.index_select(1, idx[:, 0])
        for j in range(1, idx.shape[1]):
            torch.maximum(best, h.index_select(1, idx[:, j]), out=best)
        return best

    def members(self, x: torch.Tensor, nbr: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        b, n = mask.shape
        pos, idx = flat_neighbours(nbr, mask)
        z = x.reshape(-1, x.shape[-1]).index_select(0, pos)  # (M, 5) real nodes
        e = self.num_members
        enc = list(self.enc)
        h = torch.baddbmm(enc[1], z.expand(e, -1, -1), enc[0])
        for i in range(1, len(enc) // 2):
            h = torch.baddbmm(enc[2 * i + 1], h.relu_(), enc[2 * i])
        conv = list(self.conv)
        nconv = len(conv) // 3
        for i in range(nconv):
            wl, bl, wr = conv[3 * i: 3 * i + 3]
            out = torch.baddbmm(bl, self._aggregate_max(h, idx), wl)
            h = out.baddbmm_(h, wr)
            if i < nconv - 1 or self.relu_after_last_conv:
                h.relu_()
        ab = torch.baddbmm(self.ew[1], h, self.ew[0])
        d = self.hidden
        h = torch.addcmul(ab[..., d:], ab[..., :d], h)
        # global max pooling over each graph's real nodes (a graph without nodes pools to zeros, as GtGNet)
        grid = h.new_full((e, b * n, d), float("-inf")).index_copy_(1, pos, h)
        g = grid.view(e, b, n, d).amax(dim=2)
        g = torch.where(mask.any(dim=1)[None, :, None], g, torch.zeros((), dtype=g.dtype))
        pred = list(self.pred)
        for i in range(len(pred) // 2):
            g = torch.baddbmm(pred[2 * i + 1], g, pred[2 * i]).relu_()
        return torch.baddbmm(self.out[1], g, self.out[0]).squeeze(-1)

    def forward(self, x: torch.Tensor, nbr: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        return self.members(x, nbr, mask).mean(dim=0)

    @torch.inference_mode()
    def score_batches(self, batches, *, device: str | torch.device = "cpu") -> torch.Tensor:
        """Ensemble scores of an iterable of dense batches (dicts with x, nbr, mask), concatenated, on CPU."""
        out = [self(b["x"].to(device), b["nbr"].to(device), b["mask"].to(device)).cpu() for b in batches]
        scores = torch.cat(out) if out else torch.zeros(0)
        if not bool(torch.isfinite(scores).all()):  # never NaN rows in a dump (weights are checked on load)
            from gtg_data.errors import GtgDataError

            raise GtgDataError(f"the fused ensemble gave {int((~torch.isfinite(scores)).sum())} non-finite score(s); "
                               "its weights or the input are broken, no scores are written")
        return scores
