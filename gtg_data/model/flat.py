"""FlatEnsemble: the CPU scoring form of an Ensemble, on the real nodes of a CSR batch (no dense padding).

Eval-only, same scores as Ensemble.forward to float rounding, and torch-free: the weights are NumPy arrays
(from an Ensemble, or from a run's scoring export, gtg_data.model.export), the matmuls np.matmul into
buffers kept between batches, the rest compiled kernels. What makes it fast on a CPU:
* BatchNorm folded into the Linear before it (fold_bn, at export), and the hidden width zero-padded to a
  multiple of 8 (71 -> 72): small matmuls run markedly faster on aligned widths, and the padded channels
  stay exactly zero through every layer, so they change no score;
* each SAGEConv is ONE matmul [max_j h_j, h_i] @ [W_l; W_r]: a compiled kernel (gather_max_cat) writes
  the neighbour maximum and the node's own row side by side in one pass, adding the layer before's bias and
  applying its ReLU on the fly (max, + bias and ReLU commute: all are monotonic), instead of k gathers,
  k - 1 maxima, two matmuls and an add;
* the element-wise block and the global max pooling are one compiled pass (ew_max_pool) over each graph's
  nodes, with the block's biases added there, instead of a padded -inf grid, a scatter and a reduction;
* members run one after another over the shared graph structure, so each member's node matrices stay
  small enough for the caches (the batch size is chosen by measurement: gtg_data.model.scorer);
* the kernels are serial: the scorer spreads whole batches over its threads (each with its own buffers and
  a one-thread BLAS), so a batch runs start to end on one core without a barrier between its ~20 steps, which
  keeps the cores busy on a machine shared with other work too.
The NumPy references of the kernels are kept for the tests.
"""

from __future__ import annotations

import numpy as np

from gtg_data.jit import kernel

ALIGN = 8  # hidden widths are padded to a multiple of this


# --- kernels and their NumPy references ---------------------------------------------------------------

@kernel
def gather_max_cat(h, bias, idx, relu, out):  # pragma: no cover - compiled
    """out[i, :C] = max_j h[idx[i, j]] + bias, out[i, C:] = h[i] + bias (both through ReLU when `relu`);
    h (M, C), bias (C,), out (M, 2C): the previous layer's bias and ReLU, applied while gathering.

    Written so that LLVM vectorises every channel loop: row views, and unconditional stores of
    ``v if v > a else a`` (a MAXPS, same result as the comparison, NaN handling included) instead of a store
    under a branch; about 2-3x faster than the branchy form, the same bits."""
    m, c = h.shape
    k = idx.shape[1]
    for i in range(m):
        acc = out[i, :c]
        own = out[i, c:]
        row = h[idx[i, 0]]
        for ch in range(c):
            acc[ch] = row[ch]
        for j in range(1, k):
            row = h[idx[i, j]]
            for ch in range(c):
                v = row[ch]
                a = acc[ch]
                acc[ch] = v if v > a else a
        mine = h[i]
        if relu:
            for ch in range(c):
                best = acc[ch] + bias[ch]
                self_ = mine[ch] + bias[ch]
                acc[ch] = np.float32(0.0) if best < 0 else best
                own[ch] = np.float32(0.0) if self_ < 0 else self_
        else:
            for ch in range(c):
                acc[ch] = acc[ch] + bias[ch]
                own[ch] = mine[ch] + bias[ch]


def gather_max_cat_reference(h: np.ndarray, bias: np.ndarray, idx: np.ndarray, relu: bool) -> np.ndarray:
    """NumPy form of gather_max_cat."""
    out = np.concatenate([h[idx].max(axis=1) + bias, h + bias], axis=1)
    return np.maximum(out, 0) if relu else out


@kernel
def bias_act(h, bias, relu):  # pragma: no cover - compiled
    """h += bias in place (then ReLU when `relu`): one pass instead of NumPy's two; h (M, C), bias (C,)."""
    m, c = h.shape
    for i in range(m):
        for ch in range(c):
            v = h[i, ch] + bias[ch]
            if relu and v < 0:
                v = 0.0
            h[i, ch] = v


def bias_act_reference(h: np.ndarray, bias: np.ndarray, relu: bool) -> np.ndarray:
    """NumPy form of bias_act (a new array)."""
    out = h + bias
    return np.maximum(out, 0) if relu else out


@kernel
def ew_max_pool(ab, bias, h, ptr, out):  # pragma: no cover - compiled
    """out[g] = max over graph g's nodes of a * h + b, with [a, b] = ab + bias (ab (M, 2C), bias (2C,)); a graph
    without nodes gives 0."""
    c = h.shape[1]
    for g in range(len(ptr) - 1):
        lo, hi = ptr[g], ptr[g + 1]
        for ch in range(c):
            if hi <= lo:
                out[g, ch] = 0.0
                continue
            ba, bb = bias[ch], bias[c + ch]
            best = (ab[lo, ch] + ba) * h[lo, ch] + (ab[lo, c + ch] + bb)
            for i in range(lo + 1, hi):
                v = (ab[i, ch] + ba) * h[i, ch] + (ab[i, c + ch] + bb)
                if v > best:
                    best = v
            out[g, ch] = best


def ew_max_pool_reference(ab: np.ndarray, bias: np.ndarray, h: np.ndarray, ptr: np.ndarray) -> np.ndarray:
    """NumPy form of ew_max_pool."""
    c = h.shape[1]
    ab = ab + bias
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

def flat_neighbours_np(nbr: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """NumPy form of gtg_data.model.net.flat_neighbours: (dense rows of the real nodes (M,), their neighbours
    as rows of the real-node list (M, k)), for a dense batch's nbr (B, N, k) and mask (B, N)."""
    b, n, k = nbr.shape
    pos = np.flatnonzero(mask.reshape(-1))
    inv = np.full(b * n, -1, np.int64)
    inv[pos] = np.arange(len(pos))
    dense_idx = nbr.astype(np.int64) + (np.arange(b, dtype=np.int64) * n)[:, None, None]
    return pos, inv[dense_idx.reshape(b * n, k)[pos]]


def flat_batch(csr, *, max_nodes: int = 140, inside_only: bool = False, k: int | None = None) -> dict:
    """The real nodes of a CSR block (NumPy): x (M, 5) float32, idx (M, k) int64 rows of x, ptr (B+1,) int64.

    The nodes, features and neighbours are exactly those of densify's dense batch (inside_only drops the
    outside nodes and rebuilds the kNN graph among the inside ones, through densify itself)."""
    from gtg_data.graphs.csr import densify, node_features

    kk = csr.k if k is None else k
    if inside_only or kk != csr.k:
        d = densify(csr, max_nodes=max_nodes, inside_only=inside_only, k=kk)
        pos, idx = flat_neighbours_np(d["nbr"], d["mask"])
        x = np.ascontiguousarray(d["x"].reshape(-1, 5)[pos], np.float32)
        ptr = np.zeros(len(d["mask"]) + 1, np.int64)
        np.cumsum(d["mask"].sum(1), out=ptr[1:])
        return {"x": x, "idx": np.ascontiguousarray(idx), "ptr": ptr}
    ptr = np.asarray(csr.node_ptr, np.int64)
    counts = np.diff(ptr)
    if len(counts) and counts.max() > max_nodes:
        worst = int(np.argmax(counts))
        raise ValueError(f"graph {worst} has {int(counts[worst])} nodes, more than max_nodes={max_nodes}")
    base = ptr - ptr[0]
    idx = np.empty((len(csr.nbr), kk), np.int64)
    _add_offsets(np.ascontiguousarray(csr.nbr), base, idx)
    x = np.ascontiguousarray(node_features(csr.node_xyz, csr.node_region), np.float32)
    return {"x": x, "idx": idx, "ptr": base}


# --- the form -------------------------------------------------------------------------------------------

def _up(n: int) -> int:
    return -(-n // ALIGN) * ALIGN


def _pad(w: np.ndarray, rows: int, cols: int) -> np.ndarray:
    out = np.zeros((rows, cols), np.float32)
    out[:w.shape[0], :w.shape[1]] = w
    return out


def _pad_vec(b: np.ndarray, n: int) -> np.ndarray:
    out = np.zeros(n, np.float32)
    out[:len(b)] = b
    return out


class FlatEnsemble:
    """members(batch) -> (E, B) and __call__(batch) -> (B,) float32 scores of flat_batch dicts (CPU, NumPy).

    Built from an Ensemble (its weights folded with torch) or from ScoringWeights (a run's scoring export,
    no torch needed). Holds work buffers reused between batches: one FlatEnsemble per thread."""

    def __init__(self, source):
        from gtg_data.model.export import ScoringWeights

        weights = source if isinstance(source, ScoringWeights) else ScoringWeights.from_ensemble(source)
        arch = weights.arch
        self.arch = dict(arch)
        self.relu_after_last_conv = bool(arch.get("relu_after_last_conv", False))
        self.hidden = d = _up(int(arch["hidden"]))
        self.num_members = len(weights.members)
        self.members_weights = [self._prepare(m, int(arch["num_convs"]), len(arch["predictor"]), d)
                                for m in weights.members]
        self._buffers: dict[str, np.ndarray] = {}

    @staticmethod
    def _prepare(a: dict, num_convs: int, num_pred: int, d: int):
        """One member's folded layers padded to aligned widths (the padded channels stay zero)."""
        enc = []
        ins = a["enc.0.w"].shape[0]
        for j in range(3):
            w, b = a[f"enc.{j}.w"], a[f"enc.{j}.b"]
            outs = _up(w.shape[1])
            enc.append((_pad(w, ins, outs), _pad_vec(b, outs)))
            ins = outs
        convs = [(np.concatenate([_pad(a[f"conv.{j}.w_l"], d, d), _pad(a[f"conv.{j}.w_r"], d, d)], 0),
                  _pad_vec(a[f"conv.{j}.b"], d)) for j in range(num_convs)]
        ew = (np.concatenate([_pad(a["ew.a.w"], d, d), _pad(a["ew.b.w"], d, d)], 1),
              np.concatenate([_pad_vec(a["ew.a.b"], d), _pad_vec(a["ew.b.b"], d)]))
        pred = []
        ins = d
        for j in range(num_pred):
            w = a[f"pred.{j}.w"]
            pred.append((_pad(w, ins, w.shape[1]), np.asarray(a[f"pred.{j}.b"], np.float32).copy()))
            ins = w.shape[1]
        out = (_pad(a["out.w"], ins, 1), np.asarray(a["out.b"], np.float32).copy())
        return enc, convs, ew, pred, out

    def for_thread(self) -> FlatEnsemble:
        """A copy sharing the weights, with its own work buffers (one per scoring thread)."""
        twin = object.__new__(FlatEnsemble)
        twin.__dict__.update(self.__dict__)
        twin._buffers = {}
        return twin

    def _buf(self, name: str, m: int, c: int) -> np.ndarray:
        """A C-contiguous (m, c) float32 work view, kept (and grown) between batches."""
        arr = self._buffers.get(name)
        if arr is None or arr.shape[0] < m or arr.shape[1] != c:
            arr = self._buffers[name] = np.empty((max(m, 1), c), np.float32)
        return arr[:m]

    def _member(self, weights, x: np.ndarray, idx: np.ndarray, ptr: np.ndarray) -> np.ndarray:
        enc, convs, ew, pred, out = weights
        m = x.shape[0]
        d = self.hidden
        h = x
        for j, (w, b) in enumerate(enc):
            nxt = self._buf(f"enc{j}", m, w.shape[1])
            np.matmul(h, w, out=nxt)
            if j < len(enc) - 1:
                bias_act(nxt, b, True)
            h = nxt
        bias, relu = enc[-1][1], False  # the encoder's last bias (no ReLU) is added in the first gather
        cat = self._buf("cat", m, 2 * d)
        for i, (w, b) in enumerate(convs):
            gather_max_cat(h, bias, idx, relu, cat)
            h = self._buf(f"conv{i % 2}", m, d)
            np.matmul(cat, w, out=h)
            bias, relu = b, True  # the ReLU between conv layers
        bias_act(h, bias, self.relu_after_last_conv)
        ab = self._buf("cat", m, 2 * d)
        np.matmul(h, ew[0], out=ab)
        g = np.empty((len(ptr) - 1, d), np.float32)
        ew_max_pool(ab, ew[1], h, ptr, g)
        for w, b in pred:
            g = g @ w
            g += b
            np.maximum(g, 0, out=g)
        s = g @ out[0]
        s += out[1]
        return s[:, 0]

    def members(self, batch: dict) -> np.ndarray:
        """(E, B) float32 member scores of one flat batch."""
        x = np.ascontiguousarray(batch["x"], np.float32)
        idx = np.ascontiguousarray(batch["idx"], np.int64)
        ptr = np.ascontiguousarray(batch["ptr"], np.int64)
        if len(ptr) < 2:
            return np.zeros((self.num_members, 0), np.float32)
        return np.stack([self._member(w, x, idx, ptr) for w in self.members_weights])

    def __call__(self, batch: dict) -> np.ndarray:
        """(B,) float32 ensemble mean of one flat batch."""
        return self.members(batch).mean(axis=0, dtype=np.float32)
