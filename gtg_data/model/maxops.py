"""Differentiable max aggregation and max pooling for training on the CPU, as compiled kernels.

The two reductions of GtGNet that torch runs as many memory passes: the SAGEConv neighbour maximum
(k gathers and comparisons, then a (M, C) gather whose backward is a scatter) and the global max pooling
(a -inf padded grid, a reduction whose backward compares the whole grid with the maximum again). Here each
forward is one pass that also records the winning row per channel (int32), and each backward one pass that
routes the gradient to it. Ties go to the first maximum (the neighbour order; the first node of the graph),
as torch.argmax and DenseSAGEMax.aggregate_max. The NumPy references are kept for the tests; CUDA tensors
use the torch forms in net.py.
"""

from __future__ import annotations

import numpy as np
import torch

from gtg_data.jit import kernel, parallel_kernel, prange


@parallel_kernel
def _gather_max_arg(h, idx, out, arg):  # pragma: no cover - compiled
    m, c = h.shape
    k = idx.shape[1]
    for i in prange(m):
        r = idx[i, 0]
        for ch in range(c):
            out[i, ch] = h[r, ch]
            arg[i, ch] = r
        for j in range(1, k):
            r = idx[i, j]
            for ch in range(c):
                v = h[r, ch]
                if v > out[i, ch]:
                    out[i, ch] = v
                    arg[i, ch] = r


@kernel
def _scatter_rows(grad, arg, out):  # pragma: no cover - compiled
    """out[arg[i, c], c] += grad[i, c] (out zeroed by the caller); sequential: rows collide."""
    m, c = grad.shape
    for i in range(m):
        for ch in range(c):
            r = arg[i, ch]
            if r >= 0:
                out[r, ch] += grad[i, ch]


@parallel_kernel
def _segment_max_arg(v, ptr, out, arg):  # pragma: no cover - compiled
    c = v.shape[1]
    for g in prange(len(ptr) - 1):
        lo, hi = ptr[g], ptr[g + 1]
        for ch in range(c):
            if hi <= lo:
                out[g, ch] = 0.0
                arg[g, ch] = -1
            else:
                out[g, ch] = v[lo, ch]
                arg[g, ch] = lo
        for i in range(lo + 1, hi):
            for ch in range(c):
                if v[i, ch] > out[g, ch]:
                    out[g, ch] = v[i, ch]
                    arg[g, ch] = i


def gather_max_arg_reference(h: np.ndarray, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(max_j h[idx[i, j]], the row idx[i, j] of the first maximum), per node and channel."""
    vals = h[idx]  # (M, k, C)
    j = vals.argmax(axis=1)
    return np.take_along_axis(vals, j[:, None, :], 1)[:, 0], np.take_along_axis(idx, j, 1)


def segment_max_arg_reference(v: np.ndarray, ptr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per graph (rows ptr[g]:ptr[g+1]) the channel maxima and their first rows; an empty graph gives 0, -1."""
    b, c = len(ptr) - 1, v.shape[1]
    out, arg = np.zeros((b, c), v.dtype), np.full((b, c), -1, np.int64)
    for g in range(b):  # reference only: a loop per graph
        lo, hi = ptr[g], ptr[g + 1]
        if hi > lo:
            out[g] = v[lo:hi].max(axis=0)
            arg[g] = lo + v[lo:hi].argmax(axis=0)
    return out, arg


def _np(t: torch.Tensor) -> np.ndarray:
    return t.detach().contiguous().numpy()


def _route_to_argmax(ctx, grad):
    """The backward of both reductions: each output gradient goes to the row that won its maximum."""
    (arg,) = ctx.saved_tensors
    out = torch.zeros(ctx.rows, grad.shape[1], dtype=grad.dtype)
    _scatter_rows(_np(grad), arg.numpy(), out.numpy())
    return out, None


class GatherMax(torch.autograd.Function):
    """out[i] = max_j h[idx[i, j]] per channel; the gradient goes to the first maximum's row."""

    @staticmethod
    def forward(ctx, h, idx):
        hc = h.detach().contiguous()
        m, c = hc.shape
        out = torch.empty(idx.shape[0], c, dtype=h.dtype)
        arg = torch.empty(idx.shape[0], c, dtype=torch.int32)
        _gather_max_arg(hc.numpy(), _np(idx).astype(np.int64, copy=False), out.numpy(), arg.numpy())
        ctx.save_for_backward(arg)
        ctx.rows = m
        return out

    backward = staticmethod(_route_to_argmax)


class SegmentMax(torch.autograd.Function):
    """g[b] = max over rows ptr[b]:ptr[b+1] of v per channel (0 for an empty graph); gradient to the first maximum."""

    @staticmethod
    def forward(ctx, v, ptr):
        vc = v.detach().contiguous()
        b = len(ptr) - 1
        out = torch.empty(b, vc.shape[1], dtype=v.dtype)
        arg = torch.empty(b, vc.shape[1], dtype=torch.int32)
        _segment_max_arg(vc.numpy(), _np(ptr).astype(np.int64, copy=False), out.numpy(), arg.numpy())
        ctx.save_for_backward(arg)
        ctx.rows = vc.shape[0]
        return out

    backward = staticmethod(_route_to_argmax)
