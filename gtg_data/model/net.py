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


@dataclass(frozen=True, kw_only=True)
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
        object.__setattr__(self, "predictor", tuple(int(v) for v in self.predictor))


class DenseSAGEMax(nn.Module):
    """SAGEConv with max aggregation on dense neighbour lists; parameter names match PyG's SAGEConv."""

    def __init__(self, in_dim: int, out_dim: int):
        super().__init__()
        self.lin_l = nn.Linear(in_dim, out_dim, bias=True)  # applied to the aggregated neighbours
        self.lin_r = nn.Linear(in_dim, out_dim, bias=False)  # applied to the node itself (root weight)

    @staticmethod
    def aggregate_max(flat: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
        """max_j h_j over each node's neighbours, for node features (M, C) and neighbour rows idx (M, k).

        The argmax runs as k - 1 element-wise comparisons into a uint8 slot map (first maximum wins, as
        torch.argmax), far faster on CPU than argmax over a middle dimension; then one differentiable gather,
        so the backward pass is a single (M, C) scatter. Without gradient only the running maximum is kept.
        """
        m, c = flat.shape
        k = idx.shape[1]
        track = torch.is_grad_enabled() and flat.requires_grad
        if track and flat.device.type == "cpu" and flat.dtype == torch.float32:
            from gtg_data.model.maxops import GatherMax  # training on the CPU: one compiled pass each way

            return GatherMax.apply(flat, idx)
        with torch.no_grad():
            best = flat.index_select(0, idx[:, 0])
            arg = torch.zeros(m, c, dtype=torch.uint8, device=flat.device) if track else None
            for j in range(1, k):
                v = flat.index_select(0, idx[:, j])
                if track:
                    arg.masked_fill_(v > best, j)
                torch.maximum(best, v, out=best)
        if not track:
            return best
        src = idx.gather(1, arg.long())  # (M, C) row of the maximum, per channel
        return flat.gather(0, src)

    def forward(self, h: torch.Tensor, nbr: torch.Tensor) -> torch.Tensor:
        """Dense form: h (B, N, C), nbr (B, N, k) local indices -> (B, N, C_out)."""
        b, n, c = h.shape
        idx = (nbr.long() + (torch.arange(b, device=h.device) * n)[:, None, None]).reshape(b * n, -1)
        flat = h.reshape(b * n, c)
        return (self.lin_l(self.aggregate_max(flat, idx)) + self.lin_r(flat)).reshape(b, n, -1)

    def forward_flat(self, h: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
        """Flat form on real nodes only: h (M, C), idx (M, k) rows of h."""
        return self.lin_l(self.aggregate_max(h, idx)) + self.lin_r(h)


def flat_neighbours(nbr: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(rows of the real nodes in the dense layout (M,), their neighbours as rows of the real-node list (M, k))."""
    b, n, k = nbr.shape
    pos = mask.reshape(-1).nonzero().squeeze(1)
    inv = torch.full((b * n,), -1, dtype=torch.long, device=nbr.device)
    inv[pos] = torch.arange(len(pos), device=nbr.device)
    dense_idx = nbr.long() + (torch.arange(b, device=nbr.device) * n)[:, None, None]
    return pos, inv[dense_idx.reshape(b * n, k)[pos]]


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

    def matmul_flops(self, num_nodes: int) -> int:
        """Multiply-add FLOPs (2 per MAC) of the Linear layers for one graph of `num_nodes` real nodes.

        Counted from the architecture: per node the encoder, both linears of every SAGEConv and the
        element-wise block's a(h), b(h); per graph the predictor. Aggregation, pooling and activations are
        memory-bound and not counted (they have no multiply-adds).
        """
        c = self.config
        d = c.hidden
        enc = c.in_dim * d + d * 2 * d + 2 * d * d
        per_node = enc + c.num_convs * 2 * d * d + 2 * d * d
        widths = (d, *c.predictor, 1)
        per_graph = sum(widths[i] * widths[i + 1] for i in range(len(widths) - 1))
        return 2 * (int(num_nodes) * per_node + per_graph)

    def arch(self) -> dict:
        """Architecture identity stored in checkpoints."""
        return {"name": "GtGNet", **to_dict(self.config)}

    def encode_flat(self, z: torch.Tensor) -> torch.Tensor:
        """Node encoder (eq:encoding-mlp) on real-node features (M, 5)."""
        for i, (lin, bn) in enumerate(zip(self.enc_lin, self.enc_bn)):
            z = bn(lin(z))
            if i < len(self.enc_lin) - 1:
                z = torch.relu(z)
        return z

    def node_embeddings_flat(self, x: torch.Tensor, nbr: torch.Tensor, mask: torch.Tensor):
        """Refined embeddings of the real nodes (M, d_h) and their dense rows (M,).

        All per-node work runs on the real nodes only (no padding compute); the dense layout serves only to
        find each node's neighbours, and BatchNorm sees exactly the real nodes, as PyG's BN over a Batch.
        """
        pos, idx = flat_neighbours(nbr, mask)
        h = self.encode_flat(x.reshape(-1, x.shape[-1]).index_select(0, pos))
        for i, conv in enumerate(self.convs):
            h = conv.forward_flat(h, idx)
            if i < len(self.convs) - 1 or self.config.relu_after_last_conv:
                h = torch.relu(h)
        return self.ew_a(h) * h + self.ew_b(h), pos

    def node_embeddings(self, x: torch.Tensor, nbr: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """Refined node embeddings in the dense layout (B, N, d_h); padding rows are zero."""
        h, pos = self.node_embeddings_flat(x, nbr, mask)
        out = h.new_zeros(mask.numel(), h.shape[-1])
        out[pos] = h
        return out.reshape(*mask.shape, -1)

    def forward(self, x: torch.Tensor, nbr: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        h, pos = self.node_embeddings_flat(x, nbr, mask)
        if torch.is_grad_enabled() and h.requires_grad and h.device.type == "cpu" and h.dtype == torch.float32:
            # training on the CPU: the real nodes are graph-contiguous (pos ascends), so pool per segment in
            # one compiled pass, the gradient routed to the first maximum (maxops.SegmentMax)
            from gtg_data.model.maxops import SegmentMax

            ptr = torch.zeros(mask.shape[0] + 1, dtype=torch.long)
            torch.cumsum(mask.sum(dim=1), 0, out=ptr[1:])
            g = SegmentMax.apply(h, ptr)
            for lin, bn in zip(self.pred_lin, self.pred_bn):
                g = torch.relu(bn(lin(g)))
            return self.pred_out(g).squeeze(-1)
        # global max pooling over real nodes: scatter into a -inf padded (B*N, C) grid, max per graph
        grid = h.new_full((mask.numel(), h.shape[-1]), float("-inf"))
        grid = grid.index_copy(0, pos, h)
        g = grid.reshape(*mask.shape, -1).amax(dim=1)
        # a graph without real nodes (no scene point near the candidate) pools to zeros, as PyG's scatter-max
        # gives for an empty segment, instead of -inf (which would turn the whole batch's BatchNorm into NaN)
        g = torch.where(mask.any(dim=1, keepdim=True), g, torch.zeros_like(g))
        for lin, bn in zip(self.pred_lin, self.pred_bn):
            g = torch.relu(bn(lin(g)))
        return self.pred_out(g).squeeze(-1)
