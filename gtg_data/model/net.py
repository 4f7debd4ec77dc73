"""GtGNet: the GtG 2.0 grasp scorer (paper, sub:m3) on dense batches, computed with gathers.

encoder MLP 5 -> d_h -> 2 d_h -> d_h (Linear, BN, ReLU; the last without ReLU, eq:encoding-mlp)
-> 3 x SAGEConv(max) h_i' = lin_l(max_j h_j) + lin_r(h_i) (PyG's SAGEConv(aggr="max") exactly: bias on lin_l)
-> element-wise transformation h' = a(h) * h + b(h) (a, b: Linear d_h -> d_h)
-> global max pooling over the real nodes (mask) -> predictor MLP d_h -> 256 -> 128 -> 1 (BN + ReLU).

Batch normalisation statistics are taken over real nodes only (padding changes nothing), as PyG's
BatchNorm over a Batch's node matrix.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from gtg_data.config import to_dict


@dataclass
class GtGNetConfig:
    """Architecture hyper-parameters; the defaults reproduce the paper's parameter counts."""

    in_dim: int = 5  # node features: x, y, z + one-hot [inside, outside] (paper, subsec:m2)
    hidden: int = 71  # d_h; 71 gives 114,279 parameters per model = "0.11 M" and 0.57 M for five (paper, sub:m5)
    num_convs: int = 3  # SAGEConv layers (paper: three)
    predictor: tuple = (256, 128)  # predictor hidden widths (paper: W1' 256 x d_h, W2' 128 x 256)
    relu_after_last_conv: bool = False  # ReLU between conv layers only; the element-wise block follows the last

    def __post_init__(self):
        if self.hidden < 1 or self.num_convs < 1 or self.in_dim < 1:
            raise ValueError(f"GtGNetConfig: hidden, num_convs and in_dim must be >= 1, got {self}")
        self.predictor = tuple(int(v) for v in self.predictor)


def masked_batchnorm(bn: nn.BatchNorm1d, h: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """BatchNorm over the real nodes of a dense (B, N, C) tensor; padding slots come back as zeros."""
    out = torch.zeros_like(h)
    out[mask] = bn(h[mask])
    return out


class DenseSAGEMax(nn.Module):
    """SAGEConv with max aggregation on dense neighbour lists; parameter names match PyG's SAGEConv."""

    def __init__(self, in_dim: int, out_dim: int):
        super().__init__()
        self.lin_l = nn.Linear(in_dim, out_dim, bias=True)  # applied to the aggregated neighbours
        self.lin_r = nn.Linear(in_dim, out_dim, bias=False)  # applied to the node itself (root weight)

    @staticmethod
    def aggregate_max(h: torch.Tensor, nbr: torch.Tensor) -> torch.Tensor:
        """max_j h_j over each node's neighbours: the argmax found without gradient, then one differentiable gather.

        The argmax runs as k - 1 element-wise comparisons (first maximum wins, as torch.argmax), which on CPU
        is far faster than argmax over a middle dimension; the backward pass is a single scatter of (B*N, C).
        """
        b, n, c = h.shape
        k = nbr.shape[-1]
        flat = h.reshape(b * n, c)
        idx = (nbr.long() + (torch.arange(b, device=h.device) * n)[:, None, None]).reshape(b * n, k)
        with torch.no_grad():
            best = flat[idx[:, 0]]
            src = idx[:, :1].expand(b * n, c)
            for j in range(1, k):
                v = flat[idx[:, j]]
                better = v > best
                best = torch.where(better, v, best)
                src = torch.where(better, idx[:, j:j + 1], src)
        return flat.gather(0, src).reshape(b, n, c)

    def forward(self, h: torch.Tensor, nbr: torch.Tensor) -> torch.Tensor:
        return self.lin_l(self.aggregate_max(h, nbr)) + self.lin_r(h)


class GtGNet(nn.Module):
    """One GtG 2.0 scorer. forward(x (B,N,5), nbr (B,N,k), mask (B,N)) -> scores (B,)."""

    def __init__(self, config: GtGNetConfig | None = None):
        super().__init__()
        self.config = config = config or GtGNetConfig()
        d = config.hidden
        self.enc_lin = nn.ModuleList([nn.Linear(config.in_dim, d), nn.Linear(d, 2 * d), nn.Linear(2 * d, d)])
        self.enc_bn = nn.ModuleList([nn.BatchNorm1d(d), nn.BatchNorm1d(2 * d), nn.BatchNorm1d(d)])
        self.convs = nn.ModuleList([DenseSAGEMax(d, d) for _ in range(config.num_convs)])
        self.ew_a = nn.Linear(d, d)  # slope a(h)
        self.ew_b = nn.Linear(d, d)  # bias b(h)
        widths = (d, *config.predictor)
        self.pred_lin = nn.ModuleList([nn.Linear(widths[i], widths[i + 1]) for i in range(len(config.predictor))])
        self.pred_bn = nn.ModuleList([nn.BatchNorm1d(w) for w in config.predictor])
        self.pred_out = nn.Linear(widths[-1], 1)

    def num_parameters(self) -> int:
        """Trainable parameters (BN running statistics excluded)."""
        return sum(p.numel() for p in self.parameters() if p.requires_grad)

    def arch(self) -> dict:
        """Architecture identity stored in checkpoints."""
        return {"name": "GtGNet", **to_dict(self.config)}

    def encode(self, x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """Node encoder on the real nodes only (eq:encoding-mlp), scattered back to dense."""
        z = x[mask]
        for i, (lin, bn) in enumerate(zip(self.enc_lin, self.enc_bn)):
            z = bn(lin(z))
            if i < len(self.enc_lin) - 1:
                z = torch.relu(z)
        h = x.new_zeros(*mask.shape, z.shape[-1])
        h[mask] = z
        return h

    def node_embeddings(self, x: torch.Tensor, nbr: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """Refined node embeddings after convs and the element-wise transformation, (B, N, d_h)."""
        h = self.encode(x, mask)
        for i, conv in enumerate(self.convs):
            h = conv(h, nbr)
            if i < len(self.convs) - 1 or self.config.relu_after_last_conv:
                h = torch.relu(h)
        return self.ew_a(h) * h + self.ew_b(h)

    def forward(self, x: torch.Tensor, nbr: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        h = self.node_embeddings(x, nbr, mask)
        g = h.masked_fill(~mask[..., None], float("-inf")).amax(dim=1)  # global max pool over real nodes
        for lin, bn in zip(self.pred_lin, self.pred_bn):
            g = torch.relu(bn(lin(g)))
        return self.pred_out(g).squeeze(-1)
