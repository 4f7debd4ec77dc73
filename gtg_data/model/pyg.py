"""The same GtGNet built from torch_geometric layers (reference for equivalence tests and benchmarks).

PyG is a dev extra: it is imported only when this module's functions are called.
"""

from __future__ import annotations

import torch
from torch import nn

from gtg_data.model.net import GtGNet


class PygGtGNet(nn.Module):
    """GtGNet with torch_geometric.nn.SAGEConv(aggr="max") and global_max_pool, sharing a GtGNet's weights."""

    def __init__(self, dense: GtGNet):
        super().__init__()
        from torch_geometric.nn import SAGEConv

        self.dense = dense  # encoder, element-wise block and predictor are shared modules
        d = dense.config.hidden
        self.convs = nn.ModuleList([SAGEConv(d, d, aggr="max") for _ in dense.convs])
        for pc, dc in zip(self.convs, dense.convs):
            pc.lin_l.weight = dc.lin_l.weight
            pc.lin_l.bias = dc.lin_l.bias
            pc.lin_r.weight = dc.lin_r.weight

    def forward(self, x: torch.Tensor, edge_index: torch.Tensor, batch: torch.Tensor, num_graphs: int) -> torch.Tensor:
        from torch_geometric.nn import global_max_pool

        m = self.dense
        z = x
        for i, (lin, bn) in enumerate(zip(m.enc_lin, m.enc_bn)):
            z = bn(lin(z))
            if i < len(m.enc_lin) - 1:
                z = torch.relu(z)
        for i, conv in enumerate(self.convs):
            z = conv(z, edge_index)
            if i < len(self.convs) - 1 or m.config.relu_after_last_conv:
                z = torch.relu(z)
        z = m.ew_a(z) * z + m.ew_b(z)
        g = global_max_pool(z, batch, size=num_graphs)
        for lin, bn in zip(m.pred_lin, m.pred_bn):
            g = torch.relu(bn(lin(g)))
        return m.pred_out(g).squeeze(-1)
