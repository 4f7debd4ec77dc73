"""Grasp non-maximum suppression with graspnetAPI's semantics (gpg.md §12, graspnet.md §c.2).

Sort by score (column 0) descending -- a *stable* sort, so equal scores keep their input order --
then greedily keep the best remaining grasp and remove every later grasp whose translation distance
AND rotation distance arccos(clip((trace(Ri Rj^T) - 1) / 2, -1, 1)) are both strictly below the
thresholds. No 180-degree finger-swap symmetry. One implementation serves the dual-cloud merge
(5 mm / 1 deg) and the evaluator (3 cm / 30 deg).

Speed: translations are hashed into a grid of cell = translation threshold; candidate pairs come
only from the 27 neighbouring cells and only from earlier ranks. The greedy pass runs block by block
in rank order; inside a block it is resolved by vectorised rounds (a grasp is kept once every earlier
suppressor is removed, removed once an earlier suppressor is kept), which is exactly the sequential
greedy result.
"""

from __future__ import annotations

import numpy as np

from gtg_data.grasp import COL_ROT, COL_SCORE, COL_TRANS, GraspArray

_OFFSETS = np.array([(dx, dy, dz) for dx in (-1, 0, 1) for dy in (-1, 0, 1) for dz in (-1, 0, 1)], np.int64)


def _as_array(grasps) -> np.ndarray:
    a = grasps.array if isinstance(grasps, GraspArray) else np.asarray(grasps)
    if a.ndim != 2 or a.shape[1] < 16:
        raise ValueError(f"grasps must have shape (N, 17), got {a.shape}")
    return a


def rotation_distance(Ra: np.ndarray, Rb: np.ndarray) -> np.ndarray:
    """Pairwise (row-aligned) rotation angle arccos(clip((trace(Ra Rb^T) - 1)/2, -1, 1))."""
    tr = np.einsum("nij,nij->n", Ra, Rb)
    return np.arccos(np.clip((tr - 1.0) / 2.0, -1.0, 1.0))


def _pairs_for(queries, ref, key, n, ny, nz, cells):
    """Candidate pairs (ref rank i, query rank j) with i < j, for refs in the 27 grid cells around each query."""
    if len(queries) == 0 or len(ref) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    comp = np.sort(key[ref] * n + ref)  # refs sorted by (cell, rank)
    qcell = cells[queries]
    lo_list, cnt_list = [], []
    for off in _OFFSETS:
        k = ((qcell[:, 0] + off[0]) * ny + (qcell[:, 1] + off[1])) * nz + (qcell[:, 2] + off[2])
        lo = np.searchsorted(comp, k * n)
        hi = np.searchsorted(comp, k * n + queries)  # only ranks < query rank
        lo_list.append(lo)
        cnt_list.append(hi - lo)
    lo = np.concatenate(lo_list)
    cnt = np.concatenate(cnt_list)
    owner = np.tile(queries, len(_OFFSETS))
    total = int(cnt.sum())
    if total == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    keep = cnt > 0
    lo, cnt, owner = lo[keep], cnt[keep], owner[keep]
    starts = np.repeat(lo - (np.cumsum(cnt) - cnt), cnt)
    pos = np.arange(total) + starts
    return comp[pos] % n, np.repeat(owner, cnt)


def grasp_nms(grasps, translation_thresh: float = 0.03, rotation_thresh: float = np.deg2rad(30), *,
              block_size: int = 2048) -> np.ndarray:
    """Indices (into the input rows) of the grasps NMS keeps, in sorted (score-descending, stable) order."""
    a = _as_array(grasps)
    if not np.isfinite(translation_thresh) or translation_thresh < 0:
        raise ValueError(f"translation_thresh must be a finite value >= 0, got {translation_thresh}")
    if not np.isfinite(rotation_thresh) or rotation_thresh < 0:
        raise ValueError(f"rotation_thresh must be a finite value >= 0, got {rotation_thresh}")
    if block_size < 1:
        raise ValueError(f"block_size must be >= 1, got {block_size}")
    n = len(a)
    if n == 0:
        return np.zeros(0, np.int64)
    if not np.isfinite(a[:, :16]).all():
        raise ValueError("grasps contain NaN/inf in the score, rotation or translation columns")
    order = np.argsort(-a[:, COL_SCORE].astype(np.float64), kind="stable")
    if translation_thresh == 0 or rotation_thresh == 0:
        return order  # strict "<" against 0 never holds
    t = a[order][:, COL_TRANS].astype(np.float64)
    R = a[order][:, COL_ROT].astype(np.float64).reshape(-1, 3, 3)

    # Grid cells (shifted by +1 so that neighbour offsets never wrap around an axis).
    cell = float(translation_thresh)
    span = t.max(axis=0) - t.min(axis=0)
    dims = np.floor(span / cell).astype(np.int64) + 3
    while float(dims[0]) * dims[1] * dims[2] * n > 2**62:  # keep the composite key in int64
        cell *= 2.0
        dims = np.floor(span / cell).astype(np.int64) + 3
    cells = np.floor((t - t.min(axis=0)) / cell).astype(np.int64) + 1
    ny, nz = dims[1], dims[2]
    key = (cells[:, 0] * ny + cells[:, 1]) * nz + cells[:, 2]

    def suppressing(i, j):
        if len(i):
            close = np.sqrt(((t[i] - t[j]) ** 2).sum(axis=1)) < translation_thresh
            i, j = i[close], j[close]
            close = rotation_distance(R[i], R[j]) < rotation_thresh
            i, j = i[close], j[close]
        return i, j

    state = np.zeros(n, np.int8)  # 0 undecided, 1 kept, 2 removed (indexed by rank)
    kept = np.zeros(0, np.int64)
    for a0 in range(0, n, block_size):
        queries = np.arange(a0, min(n, a0 + block_size))
        # 1) removed by a grasp kept in an earlier block
        _, j = suppressing(*_pairs_for(queries, kept, key, n, ny, nz, cells))
        state[j] = 2
        # 2) greedy inside the block among the survivors
        alive = queries[state[queries] == 0]
        i, j = suppressing(*_pairs_for(alive, alive, key, n, ny, nz, cells))
        _resolve_block(state, alive, i, j)
        kept = np.concatenate([kept, queries[state[queries] == 1]])
    kept_ranks = np.flatnonzero(state == 1)
    return order[kept_ranks]


def _resolve_block(state: np.ndarray, queries: np.ndarray, i: np.ndarray, j: np.ndarray, max_rounds: int = 64):
    """Greedy decisions for one block given its internal suppression edges i -> j (rank i < rank j)."""
    undecided = queries[state[queries] == 0]
    for _ in range(max_rounds):
        if len(undecided) == 0:
            return
        # kill: a kept suppressor removes its target
        kill = j[state[i] == 1]
        state[kill[state[kill] == 0]] = 2
        # keep: an undecided grasp with no undecided (or kept) earlier suppressor
        live = state[i] != 2
        blocked = np.zeros(len(state), bool)
        blocked[j[live]] = True
        undecided = undecided[state[undecided] == 0]
        newly = undecided[~blocked[undecided]]
        state[newly] = 1
        undecided = undecided[state[undecided] == 0]
    # Long suppression chains: finish sequentially (rare; decisions so far are final).
    if len(undecided):
        order = np.argsort(j, kind="stable")
        js, is_ = j[order], i[order]
        bounds = np.searchsorted(js, undecided), np.searchsorted(js, undecided, side="right")
        for q, lo, hi in zip(undecided, *bounds):
            state[q] = 2 if np.any(state[is_[lo:hi]] == 1) else 1


def grasp_nms_reference(grasps, translation_thresh: float = 0.03, rotation_thresh: float = np.deg2rad(30)):
    """Plain O(n^2) greedy NMS (the graspnetAPI algorithm), used to check `grasp_nms`."""
    a = _as_array(grasps).astype(np.float64)
    order = np.argsort(-a[:, COL_SCORE], kind="stable")
    t = a[order][:, COL_TRANS]
    R = a[order][:, COL_ROT].reshape(-1, 3, 3)
    alive = np.ones(len(a), bool)
    for p in range(len(a)):
        if not alive[p]:
            continue
        for q in range(p + 1, len(a)):
            if alive[q]:
                dt = np.sqrt(((t[p] - t[q]) ** 2).sum())
                tr = float(np.sum(R[p] * R[q]))
                ang = np.arccos(np.clip((tr - 1.0) / 2.0, -1.0, 1.0))
                if dt < translation_thresh and ang < rotation_thresh:
                    alive[q] = False
    return order[alive]
