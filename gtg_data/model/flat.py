"""FlatEnsemble: the CPU scoring form of an Ensemble, on the real nodes of a CSR batch (no dense padding).

Eval-only, same scores as Ensemble.forward to float rounding. What makes it fast on a CPU:
* BatchNorm folded into the Linear before it (fold_bn), and the hidden width zero-padded to a multiple of
  8 (71 -> 72): MKL's small matmuls run markedly faster on aligned widths, and the padded channels stay
  exactly zero through every layer, so they change no score;
* each SAGEConv is ONE matmul [max_j h_j, h_i] @ [W_l; W_r]: a compiled kernel (gather_max_cat) writes
  the neighbour maximum and the node's own row side by side in one pass, applying the ReLU of the layer
  before on the fly (max and ReLU commute), instead of k index_selects, k - 1 maxima, two matmuls and an add;
* the element-wise block and the global max pooling are one compiled pass (ew_max_pool) over each graph's
  nodes, instead of a padded -inf grid, a scatter and a reduction;
* members run one after another over the shared graph structure, so each member's node matrices stay
  small enough for the caches (the batch size is chosen by measurement: gtg_data.model.scorer).
The NumPy references of both kernels are kept for the tests.
"""

from __future__ import annotations

import numpy as np
import torch

from gtg_data.jit import kernel, parallel_kernel, prange
from gtg_data.model.fused import fold_bn

ALIGN = 8  # hidden widths are padded to a multiple of this


# --- kernels and their NumPy references ---------------------------------------------------------------

@parallel_kernel
def gather_max_cat(h, idx, relu, out):  # pragma: no cover - compiled
    """out[i, :C] = max_j h[idx[i, j]], out[i, C:] = h[i] (both through ReLU when `relu`); h (M, C), out (M, 2C)."""
    m, c = h.shape
    k = idx.shape[1]
    for i in prange(m):
        r = idx[i, 0]
        for ch in range(c):
            out[i, ch] = h[r, ch]
        for j in range(1, k):
            r = idx[i, j]
            for ch in range(c):
                v = h[r, ch]
                if v > out[i, ch]:
                    out[i, ch] = v
        for ch in range(c):
            own = h[i, ch]
            if relu:
                if out[i, ch] < 0:
                    out[i, ch] = 0.0
                if own < 0:
                    own = 0.0
            out[i, c + ch] = own


def gather_max_cat_reference(h: np.ndarray, idx: np.ndarray, relu: bool) -> np.ndarray:
    """NumPy form of gather_max_cat."""
    best = h[idx].max(axis=1)
    out = np.concatenate([best, h], axis=1)
    return np.maximum(out, 0) if relu else out


@parallel_kernel
def ew_max_pool(ab, h, ptr, out):  # pragma: no cover - compiled
    """out[g] = max over graph g's nodes of a * h + b, with [a, b] = ab (M, 2C); a graph without nodes gives 0."""
    c = h.shape[1]
    for g in prange(len(ptr) - 1):
        lo, hi = ptr[g], ptr[g + 1]
        for ch in range(c):
            if hi <= lo:
                out[g, ch] = 0.0
                continue
            best = ab[lo, ch] * h[lo, ch] + ab[lo, c + ch]
            for i in range(lo + 1, hi):
                v = ab[i, ch] * h[i, ch] + ab[i, c + ch]
                if v > best:
                    best = v
            out[g, ch] = best


def ew_max_pool_reference(ab: np.ndarray, h: np.ndarray, ptr: np.ndarray) -> np.ndarray:
    """NumPy form of ew_max_pool."""
    c = h.shape[1]
    v = ab[:, :c] * h + ab[:, c:]
    out = np.zeros((len(ptr) - 1, c), np.float32)
    for g in range(len(ptr) - 1):  # reference only: a loop per graph
        if ptr[g + 1] > ptr[g]:
            out[g] = v[ptr[g]:ptr[g + 1]].max(axis=0)
    return out


@kernel
def _add_offsets(nbr, node_ptr, out):  # pragma: no cover - compiled
    """Local neighbour indices (M, k) -> rows of the batch's node list (graph's first row added)."""
    for g in range(len(node_ptr) - 1):
        base = node_ptr[g]
        for i in range(node_ptr[g], node_ptr[g + 1]):
            for j in range(nbr.shape[1]):
                out[i, j] = base + nbr[i, j]


# --- batches of real nodes ------------------------------------------------------------------------------

def flat_batch(csr, *, max_nodes: int = 140, inside_only: bool = False, k: int | None = None) -> dict:
    """The real nodes of a CSR block: x (M, 5) float32, idx (M, k) int64 rows of x, ptr (B+1,) int64.

    The nodes, features and neighbours are exactly those of densify's dense batch (inside_only drops the
    outside nodes and rebuilds the kNN graph among the inside ones, through densify itself)."""
    from gtg_data.graphs.csr import densify, node_features
    from gtg_data.model.net import flat_neighbours

    kk = csr.k if k is None else k
    if inside_only or kk != csr.k:
        d = densify(csr, max_nodes=max_nodes, inside_only=inside_only, k=kk)
        mask = torch.from_numpy(d["mask"])
        pos, idx = flat_neighbours(torch.from_numpy(d["nbr"]), mask)
        x = torch.from_numpy(d["x"]).reshape(-1, 5).index_select(0, pos)
        ptr = np.zeros(len(d["mask"]) + 1, np.int64)
        np.cumsum(d["mask"].sum(1), out=ptr[1:])
        return {"x": x.contiguous(), "idx": idx.contiguous(), "ptr": torch.from_numpy(ptr)}
    ptr = np.asarray(csr.node_ptr, np.int64)
    counts = np.diff(ptr)
    if len(counts) and counts.max() > max_nodes:
        worst = int(np.argmax(counts))
        raise ValueError(f"graph {worst} has {int(counts[worst])} nodes, more than max_nodes={max_nodes}")
    base = ptr - ptr[0]
    idx = np.empty((len(csr.nbr), kk), np.int64)
    _add_offsets(np.ascontiguousarray(csr.nbr), base, idx)
    x = node_features(csr.node_xyz, csr.node_region)
    return {"x": torch.from_numpy(x), "idx": torch.from_numpy(idx), "ptr": torch.from_numpy(base)}


# --- the form -------------------------------------------------------------------------------------------

def _pad(w: torch.Tensor, rows: int, cols: int) -> torch.Tensor:
    out = torch.zeros(rows, cols, dtype=w.dtype)
    out[:w.shape[0], :w.shape[1]] = w
    return out.contiguous()


def _pad_vec(b: torch.Tensor, n: int) -> torch.Tensor:
    out = torch.zeros(n, dtype=b.dtype)
    out[:len(b)] = b
    return out


def _up(n: int) -> int:
    return -(-n // ALIGN) * ALIGN


class FlatEnsemble:
    """members(batch) -> (E, B) scores and forward(batch) -> (B,) mean of flat_batch dicts (CPU only)."""

    def __init__(self, ensemble):
        models = list(ensemble.models)
        if any(m.arch() != models[0].arch() for m in models):
            raise ValueError("FlatEnsemble needs members of one architecture")
        cfg = models[0].config
        self.relu_after_last_conv = cfg.relu_after_last_conv
        self.hidden = d = _up(cfg.hidden)
        self.num_members = len(models)
        self.members_weights = []
        with torch.no_grad():
            for m in models:
                enc = []
                ins = cfg.in_dim
                for lin, bn in zip(m.enc_lin, m.enc_bn):
                    w, b = fold_bn(lin, bn)
                    outs = _up(w.shape[1])
                    enc.append((_pad(w.detach().cpu(), ins, outs), _pad_vec(b.detach().cpu(), outs)))
                    ins = outs
                convs = []
                for conv in m.convs:
                    wl, wr = conv.lin_l.weight.t().detach().cpu(), conv.lin_r.weight.t().detach().cpu()
                    w = torch.cat([_pad(wl, d, d), _pad(wr, d, d)], 0).contiguous()  # [agg; own] @ W
                    convs.append((w, _pad_vec(conv.lin_l.bias.detach().cpu(), d)))
                wa, wb = m.ew_a.weight.t().detach().cpu(), m.ew_b.weight.t().detach().cpu()
                ew = (torch.cat([_pad(wa, d, d), _pad(wb, d, d)], 1).contiguous(),
                      torch.cat([_pad_vec(m.ew_a.bias.detach().cpu(), d), _pad_vec(m.ew_b.bias.detach().cpu(), d)]))
                pred = []
                ins = d
                for lin, bn in zip(m.pred_lin, m.pred_bn):
                    w, b = fold_bn(lin, bn)
                    pred.append((_pad(w.detach().cpu(), ins, w.shape[1]), b.detach().cpu().clone()))
                    ins = w.shape[1]
                out = (_pad(m.pred_out.weight.t().detach().cpu(), ins, 1), m.pred_out.bias.detach().cpu().clone())
                self.members_weights.append((enc, convs, ew, pred, out))

    def _member(self, weights, x: torch.Tensor, idx: np.ndarray, ptr: np.ndarray) -> torch.Tensor:
        enc, convs, ew, pred, out = weights
        h = x
        for i, (w, b) in enumerate(enc):
            h = torch.addmm(b, h, w)
            if i < len(enc) - 1:
                h.relu_()
        d = self.hidden
        m = h.shape[0]
        buf = torch.empty(m, 2 * d)
        for i, (w, b) in enumerate(convs):
            # the ReLU between conv layers is applied inside the gather, on the previous layer's output
            gather_max_cat(h.numpy(), idx, i > 0, buf.numpy())
            h = torch.addmm(b, buf, w)
        if self.relu_after_last_conv:
            h.relu_()
        ab = torch.addmm(ew[1], h, ew[0])
        g = torch.empty(len(ptr) - 1, d)
        ew_max_pool(ab.numpy(), h.numpy(), ptr, g.numpy())
        for w, b in pred:
            g = torch.addmm(b, g, w).relu_()
        return torch.addmm(out[1], g, out[0]).squeeze(-1)

    @torch.inference_mode()
    def members(self, batch: dict) -> torch.Tensor:
        x = batch["x"].contiguous()
        idx = np.ascontiguousarray(batch["idx"].numpy(), np.int64)
        ptr = np.ascontiguousarray(batch["ptr"].numpy(), np.int64)
        if len(ptr) < 2:
            return torch.zeros(self.num_members, 0)
        return torch.stack([self._member(w, x, idx, ptr) for w in self.members_weights])

    def __call__(self, batch: dict) -> torch.Tensor:
        return self.members(batch).mean(dim=0)
