"""Faithful, batched numpy GPG (ten Pas et al. 2016; `atenpas/gpg` as used by pygpg), gpg.md §3-§9.

Per sample: Darboux frame from the normals within 1 cm (§3), K orientations about the curvature axis
(§4), the finger-placement search with the middle free placement pushed forward in 5 mm steps
(§5), rejection when the closing region is empty, antipodal flags (§6), and the GraspNet 17-column
pose (§9). The hand search runs as a compiled kernel, parallel over samples
(candidates/hand_search.py); its NumPy reference, `_search_chunk`, processes a chunk of samples and all
orientations together: the cropped neighbourhoods come from a cell grid with conservative box tests
(_hood.CellGrid, no KD-tree lists) as one sample-major array, and every test is a vectorised
(orientation, point) operation followed by a segment reduction per (orientation, sample).

GraspNet translation convention: t = top - graspnet_depth * approach, where `top` is the fingertip
centre on the mid-plane between the fingers (gpg.md §9). With depth = hd - 0.02 = 0.04 the GraspNet
evaluator's fingers span exactly GPG's (bottom, top) and its palm sits on GPG's base.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from gtg_data.candidates._hood import CellGrid
from gtg_data.candidates.ball import ball_lists
from gtg_data.candidates.candidate_set import SOURCE_RAW, CandidateSet, empty_provenance
from gtg_data.candidates.cloud import PreparedCloud
from gtg_data.candidates.hand_search import search_hands
from gtg_data.config import non_content
from gtg_data.grasp import GraspArray

log = logging.getLogger(__name__)

WIDTH_MODES = ("gap", "object", "gpg_raw")
# Extra provenance columns GPG adds beyond the contract.
GPG_EXTRA = {"placement_index": np.int8, "top": np.float32, "surface": np.float32}


@dataclass(frozen=True, kw_only=True)
class GPGConfig:
    """GPG parameters; defaults = GPG cfg / pygpg values used by the paper (gpg.md §1-§6)."""

    num_samples: int = 1000  # GPG CLI fallback (pygpg: caller's argument)
    num_orientations: int = 8  # GPG CLI fallback and pygpg: 8 (22.5 deg steps)
    finger_width: float = 0.01  # fw, finger thickness along the closing axis
    hand_outer_diameter: float = 0.12  # hod, max aperture + 2 fw
    hand_depth: float = 0.06  # hd, finger length base -> tip
    hand_height: float = 0.02  # hh, HALF extent along the hand axis (hand occupies +-hh)
    init_bite: float = 0.01  # min depth the fingertips reach past the sample
    num_finger_placements: int = 10  # placements per side (GPG's n)
    deepen_step: float = 0.005  # deepenHand step (GPG hard-codes 5 mm)
    frame_radius: float = 0.01  # nn_radius of the Darboux frame estimation
    min_frame_neighbors: int = 3  # [design choice] fewer normals give a rank-deficient M -> sample skipped
    friction_cone_deg: float = 5.0  # antipodal friction cone (GPG; GPD uses 20)
    extremal_thresh: float = 0.003  # antipodal extremal band (m)
    min_viable: int = 12  # antipodal min viable points per side (GPG; GPD uses 6)
    # GraspNet output (gpg.md §9)
    graspnet_depth: float = 0.04  # [design choice] hd - 0.02: evaluator palm = GPG base; 0.02 is the alternative
    graspnet_height: float = 0.02  # GraspNet/evaluator convention (GPG checked +-hh)
    width_mode: str = "gap"  # "gap" = hod - 2 fw (GPG's checked aperture); "object" = object_width + margin;
    #                          "gpg_raw" = GPG's raw width (quirk 1, bug-compatible)
    width_margin: float = 0.01  # added to object_width in width_mode "object" (result clipped to the gap)
    # GPG quirks (gpg.md §8), False = fixed
    quirk_surface_lateral: bool = False  # quirk 2: surface = min lateral coordinate of all cropped points
    quirk_duplicate_first_neighbor: bool = False  # quirk 3: the sample point is repeated in the crop list
    # Where samples are drawn (candidates/sampling.py): "cloud" = every point (paper sub:m1, GPG) or
    # "objects" = off the table plane and away from the workspace border; the hand search sees the whole cloud.
    sample_on: str = "cloud"
    object_min_height: float = 0.01  # "objects": min height above the table plane (m)
    border_margin_px: int = 15  # "objects": min distance inside the workspace mask (pixels; depth frames only)
    chunk_samples: int = non_content(128, why="memory: samples per chunk of the numpy reference search")  # samples per chunk of the numpy reference search (memory/speed only)
    hood_cell: float = non_content(0.02, why="speed: cell of the neighbourhood pre-filter")  # m, cell of the neighbourhood pre-filter (speed only, results do not depend on it)

    def __post_init__(self):
        def positive(name):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"GPGConfig.{name} must be > 0, got {v}")

        for name in ("finger_width", "hand_outer_diameter", "hand_depth", "hand_height", "deepen_step",
                     "frame_radius", "graspnet_height", "hood_cell"):
            positive(name)
        for name in ("num_samples", "num_orientations", "num_finger_placements", "chunk_samples", "min_viable"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"GPGConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.hand_outer_diameter <= 2 * self.finger_width:
            raise ValueError(f"GPGConfig.hand_outer_diameter ({self.hand_outer_diameter}) must exceed 2 * finger_width")
        if not (0 <= self.init_bite < self.hand_depth):
            raise ValueError(f"GPGConfig.init_bite must be in [0, hand_depth), got {self.init_bite}")
        if not (np.isfinite(self.graspnet_depth) and self.graspnet_depth >= 0):
            raise ValueError(f"GPGConfig.graspnet_depth must be >= 0, got {self.graspnet_depth}")
        if not (0 < self.friction_cone_deg < 90):
            raise ValueError(f"GPGConfig.friction_cone_deg must be in (0, 90), got {self.friction_cone_deg}")
        if not self.extremal_thresh >= 0:
            raise ValueError(f"GPGConfig.extremal_thresh must be >= 0, got {self.extremal_thresh}")
        if self.width_mode not in WIDTH_MODES:
            raise ValueError(f"GPGConfig.width_mode must be one of {WIDTH_MODES}, got {self.width_mode!r}")
        if not self.width_margin >= 0:
            raise ValueError(f"GPGConfig.width_margin must be >= 0, got {self.width_margin}")
        if self.sample_on not in ("cloud", "objects"):
            raise ValueError(f"GPGConfig.sample_on must be 'cloud' or 'objects', got {self.sample_on!r}")
        if not (np.isfinite(self.object_min_height) and self.object_min_height >= 0) or self.border_margin_px < 0:
            raise ValueError("GPGConfig.object_min_height and border_margin_px must be >= 0")
        if self.min_frame_neighbors < 3:
            raise ValueError(f"GPGConfig.min_frame_neighbors must be >= 3, got {self.min_frame_neighbors}")

    @property
    def gap(self) -> float:
        """Finger gap hod - 2 fw (0.10 by default)."""
        return self.hand_outer_diameter - 2 * self.finger_width

    @property
    def hand_radius(self) -> float:
        """Neighbourhood radius of the hand search, max(hod - fw, hd, hh/2) (0.11)."""
        return max(self.hand_outer_diameter - self.finger_width, self.hand_depth, self.hand_height / 2)

    @property
    def angles(self) -> np.ndarray:
        """Orientation angles: the first K of linspace(-pi/2, pi/2, K+1)."""
        k = int(self.num_orientations)
        return np.linspace(-np.pi / 2, np.pi / 2, k + 1)[:k]

    def finger_offsets(self) -> np.ndarray:
        """(2n,) lateral finger offsets s_j: left n then right n; finger j covers y in (s_j, s_j + fw)."""
        n = int(self.num_finger_placements)
        span = self.hand_outer_diameter - self.finger_width
        base = np.linspace(0.0, span, n)
        return np.concatenate([base - span, base])

    def deepen_tops(self) -> np.ndarray:
        """Fingertip positions tried: init_bite, then + k * step while <= hand_depth (float tolerance 1e-9)."""
        steps = int(np.floor((self.hand_depth - self.init_bite) / self.deepen_step + 1e-9))
        return self.init_bite + self.deepen_step * np.arange(steps + 1)


def _flatten(lists) -> tuple[np.ndarray, np.ndarray]:
    """Neighbour lists -> (flat indices, CSR pointer)."""
    lengths = np.fromiter((len(x) for x in lists), np.int64, len(lists))
    ptr = np.zeros(len(lists) + 1, np.int64)
    np.cumsum(lengths, out=ptr[1:])
    if ptr[-1] == 0:
        return np.zeros(0, np.int64), ptr
    return np.concatenate([np.asarray(x, np.int64) for x in lists]), ptr


def _seg_reduce(ufunc, values: np.ndarray, ptr: np.ndarray, fill) -> np.ndarray:
    """ufunc.reduceat over the CSR segments along the last axis; empty segments get `fill`."""
    nseg = len(ptr) - 1
    out = np.full(values.shape[:-1] + (nseg,), fill, dtype=values.dtype)
    nonempty = ptr[1:] > ptr[:-1]
    if values.shape[-1] == 0 or not nonempty.any():
        return out
    out[..., nonempty] = ufunc.reduceat(values, ptr[:-1][nonempty], axis=-1)
    return out


def _finger_occupancy(qy, in_c, pair, P, offs, n, fw):
    """(P, 2n) finger occupancy (a point of C strictly inside y in (s_j, s_j + fw)) and a finger-test helper.

    The left offsets end where the right ones start (s_{n-1} = s_n = 0), so the 2n fingers sit on 2n - 1
    equally spaced positions. When these are disjoint with a gap (the defaults: spacing 12.2 mm > fw =
    10 mm), a point lies in at most one position: m = floor((y - s_0) / spacing + 1e-9), confirmed with
    the exact strict comparisons. The 1e-9 shift absorbs float rounding at a finger's start and can only
    move a point of the gap before position m+1 onto m+1, where the exact test rejects it, so this equals
    testing every finger. Otherwise every finger is tested. Returns (occupied, in_fingers) where
    in_fingers(idx_p) tells per point whether it lies in the left or right finger of placement idx_p.
    """
    step = (offs[n - 1] - offs[0]) / (n - 1) if n > 1 else np.inf
    if step - fw > 1e-6 * step and offs[n - 1] == offs[n]:
        pos = np.concatenate([offs[:n], offs[n + 1:]])  # 2n - 1 positions; left j = m, right j = m - (n - 1)
        npos = len(pos)
        # (|y| <= R_hand, so the position index fits int32 easily)
        m = np.floor((qy - pos[0]) * (1.0 / step) + 1e-9).astype(np.int32)
        np.maximum(m, 0, out=m)
        np.minimum(m, npos - 1, out=m)
        s_m = pos[m]
        m = np.where((qy > s_m) & (qy < s_m + fw), m, np.int32(-1))
        h = np.flatnonzero(in_c & (m >= 0))
        occ_pos = np.zeros(P * npos, bool)
        occ_pos[pair[h] * npos + m[h]] = True
        occ_pos = occ_pos.reshape(P, npos)
        occ = np.concatenate([occ_pos[:, :n], occ_pos[:, n - 1:]], axis=1)

        def in_fingers(idx_p):
            return (m == idx_p) | (m == idx_p + (n - 1))

        return occ, in_fingers
    occ = np.zeros((P, 2 * n), bool)
    qc, pc = qy[in_c], pair[in_c]
    for j in range(2 * n):
        occ[pc[(qc > offs[j]) & (qc < offs[j] + fw)], j] = True

    def in_fingers(idx_p):
        sl, sr = offs[idx_p], offs[n + idx_p]
        return ((qy > sl) & (qy < sl + fw)) | ((qy > sr) & (qy < sr + fw))

    return occ, in_fingers


def _group_ptr(keys_sorted: np.ndarray, n: int) -> np.ndarray:
    """CSR pointer of n groups from non-decreasing group keys."""
    ptr = np.zeros(n + 1, np.int64)
    np.cumsum(np.bincount(keys_sorted, minlength=n), out=ptr[1:])
    return ptr


def local_frames(cloud: PreparedCloud, sample_idx: np.ndarray, config: GPGConfig):
    """Darboux frames (gpg.md §3): returns (normal, binormal, axis) each (S,3) and an ok mask (S,).

    The normals within `frame_radius` of each sample come from the compiled grid search
    (:func:`~gtg_data.candidates.ball.ball_lists`: the KD-tree ball query's lists, in index order).
    """
    pts, nrm = cloud.points, cloud.normals
    flat, ptr = ball_lists(pts, pts[sample_idx], config.frame_radius)
    counts = np.diff(ptr)
    n = nrm[flat]
    outer = (n[:, :, None] * n[:, None, :]).reshape(-1, 9)
    M = _seg_reduce(np.add, outer.T, ptr, 0.0).T.reshape(-1, 3, 3)
    nsum = _seg_reduce(np.add, n.T, ptr, 0.0).T
    ok = counts >= config.min_frame_neighbors
    M[~ok] = np.eye(3)
    _, vecs = np.linalg.eigh(M)
    axis = vecs[:, :, 0]  # smallest eigenvalue: curvature axis
    # [design choice] the eigenvector sign is arbitrary (Eigen's too); fix it (largest |component| > 0)
    # so results do not depend on the LAPACK path. A flip maps theta to -theta.
    big = np.take_along_axis(axis, np.abs(axis).argmax(axis=1)[:, None], axis=1)[:, 0]
    axis[big < 0] *= -1.0
    normal = vecs[:, :, 2]  # largest eigenvalue: normal, sign towards sum n
    flip = np.einsum("ij,ij->i", normal, nsum) < 0
    normal[flip] *= -1.0
    binormal = np.cross(axis, normal)
    return normal, binormal, axis, ok


def hand_frames(normal, binormal, axis, angles, paired: bool = False) -> np.ndarray:
    """Hand frames H = F diag(-1,1,-1) Rz(theta); columns approach, binormal (closing), axis.

    (S,K,3,3) for every sample x angle, or (S,3,3) with `paired=True` (one angle per sample).
    """
    if paired:
        c = np.cos(angles)[:, None]
        s = np.sin(angles)[:, None]
        approach = -c * normal + s * binormal
        closing = s * normal + c * binormal
        return np.stack([approach, closing, -axis], axis=-1)
    c = np.cos(angles)[None, :, None]
    s = np.sin(angles)[None, :, None]
    approach = -c * normal[:, None] + s * binormal[:, None]
    closing = s * normal[:, None] + c * binormal[:, None]
    hax = np.broadcast_to(-axis[:, None], approach.shape)
    return np.stack([approach, closing, hax], axis=-1)


def _search_chunk(grid: CellGrid, samples, normal, binormal, axis, n_all, config: GPGConfig):
    """NumPy reference of the hand search (the compiled :func:`~gtg_data.candidates.hand_search.search_hands`
    must equal it): one chunk of samples and all orientations. Returns a dict of (K, S) arrays.

    Stage 0 crops every sample's neighbourhood to the slab |q_z| < hh (CellGrid.crop) and projects the
    points on the sample frame once: (d.n, d.b) give every orientation's coordinates by a 2-D rotation.
    Stage 1 runs on every (orientation, point): the approach coordinate and its minimum per
    (orientation, sample), which decides GPG's first test (nothing behind the base, C non-empty) for
    most hypotheses. Stage 2 keeps only the points of the surviving (orientation, sample) pairs with
    q_x < hand_depth (points in front of the deepest fingertip are never tested) as one pair-major
    1-D array and runs the finger, deepen, closing-region and antipodal tests on it, with one segment
    reduction per pair for each quantity. `n_all` (uncropped neighbourhood sizes) is only needed by quirk 3.
    """
    S = len(samples)
    angles = config.angles
    K = len(angles)
    fw, hd, hh = config.finger_width, config.hand_depth, config.hand_height
    n_pl = int(config.num_finger_placements)
    offs = config.finger_offsets()
    tops = config.deepen_tops()
    top0 = tops[0]
    res = dict(valid=np.zeros((K, S), bool), idx=np.zeros((K, S), np.int64), top=np.zeros((K, S)),
               center=np.zeros((K, S)), surface=np.zeros((K, S)), gpg_width_raw=np.zeros((K, S)),
               object_width=np.zeros((K, S)), half=np.zeros((K, S), bool), full=np.zeros((K, S), bool))

    # Stage 0: cropped neighbourhoods (sample-major), projected on (normal, binormal, axis).
    pos, seg, dx, dy, dz, qa = grid.crop(grid.points[grid.inverse[samples]], axis, config.hand_radius, hh)
    qz = -qa
    ptr = _group_ptr(seg, S)
    n_crop = np.diff(ptr)

    def per_point(v):  # per-sample value -> per cropped point
        return np.repeat(v, n_crop)

    dn = dx * per_point(normal[:, 0]) + dy * per_point(normal[:, 1]) + dz * per_point(normal[:, 2])
    db = dx * per_point(binormal[:, 0]) + dy * per_point(binormal[:, 1]) + dz * per_point(binormal[:, 2])
    # normals in the sample frame, for the antipodal test
    pn = grid.normals[pos]
    nn = pn[:, 0] * per_point(normal[:, 0]) + pn[:, 1] * per_point(normal[:, 1]) + pn[:, 2] * per_point(normal[:, 2])
    nb = (pn[:, 0] * per_point(binormal[:, 0]) + pn[:, 1] * per_point(binormal[:, 1])
          + pn[:, 2] * per_point(binormal[:, 2]))
    cos_t, sin_t = np.cos(angles), np.sin(angles)

    # Stage 1: first evaluateFingers test at top0 for every hypothesis.
    qx_all = np.multiply.outer(-cos_t, dn)  # (K, m) approach coordinate -c dn + s db
    qx_all += np.multiply.outer(sin_t, db)
    minx = _seg_reduce(np.minimum, qx_all, ptr, np.inf)  # (K, S)
    feasible0 = (minx >= top0 - hd) & (minx < top0)  # nothing behind the base; C non-empty
    pk, ps = np.nonzero(feasible0)
    P = len(pk)
    if P == 0:
        return res

    # Stage 2: the points of the surviving pairs with q_x < hd, pair-major ((k, s) order as pk, ps).
    pts_k = [np.flatnonzero(feasible0[k, seg] & (qx_all[k] < hd)) for k in range(K)]  # sorted: by sample
    pcnt = np.stack([np.diff(np.searchsorted(i, ptr)) for i in pts_k])[pk, ps]  # points per pair
    pt = np.concatenate(pts_k)
    qx, qy = np.empty(len(pt)), np.empty(len(pt))
    o = 0
    for k, i in enumerate(pts_k):
        sl = slice(o, o + len(i))
        np.take(qx_all[k], i, out=qx[sl])
        np.multiply(dn[i], sin_t[k], out=qy[sl])
        qy[sl] += cos_t[k] * db[i]
        o += len(i)
    pair = np.repeat(np.arange(P), pcnt)
    pptr = np.zeros(P + 1, np.int64)
    np.cumsum(pcnt, out=pptr[1:])

    def rep(v):  # per-pair value -> per point
        return np.repeat(v, pcnt)

    # Finger occupancy at top0: points of C inside each finger, per pair.
    occ, in_fingers = _finger_occupancy(qy, qx < top0, pair, P, offs, n_pl, fw)
    free = ~occ
    placement = free[:, :n_pl] & free[:, n_pl:]
    count = placement.sum(axis=1)
    valid = count > 0
    rank = np.ceil(count / 2.0).astype(np.int64)  # middle placement: list[ceil(len/2) - 1]
    cums = np.cumsum(placement, axis=1)
    idx = np.argmax(placement & (cums == rank[:, None]), axis=1)  # (P,)

    # deepenHand: the two fingers of placement idx move forward while nothing lies behind the base and
    # no point with q_x < top enters them; both conditions are monotone in top, so the deepest feasible
    # top follows from the per-pair minima of q_x over all points and over the points inside the fingers.
    min_fx = _seg_reduce(np.minimum, np.where(in_fingers(rep(idx)), qx, np.inf), pptr, np.inf)
    minx_p = minx[pk, ps]
    if len(tops) > 1:
        ok_steps = (minx_p[None] >= (tops[1:, None] - hd)) & (min_fx[None] >= tops[1:, None])
        steps = np.logical_and.accumulate(ok_steps, axis=0).sum(axis=0)
    else:
        steps = np.zeros(P, np.int64)
    top = tops[steps]
    bottom = top - hd

    # Closing region of placement idx at the final top.
    left, right = offs[idx] + fw, offs[n_pl + idx]
    close = (qx > rep(bottom)) & (qx < rep(top)) & (qy > rep(left)) & (qy < rep(right))
    ci = np.flatnonzero(close)
    c_pair = pair[ci]
    cptr = _group_ptr(c_pair, P)
    valid &= cptr[1:] > cptr[:-1]
    ccnt = np.diff(cptr)

    def crep(v):  # per-pair value -> per closing point
        return np.repeat(v, ccnt)

    c_qx, c_qy, c_pt = qx[ci], qy[ci], pt[ci]
    c_qz = qz[c_pt]
    min_cx = _seg_reduce(np.minimum, c_qx, cptr, np.inf)
    max_cx = _seg_reduce(np.maximum, c_qx, cptr, -np.inf)
    min_cy = _seg_reduce(np.minimum, c_qy, cptr, np.inf)
    max_cy = _seg_reduce(np.maximum, c_qy, cptr, -np.inf)
    if config.quirk_surface_lateral:
        # quirk 2: lateral minimum over all cropped points (incl. those beyond hand_depth, dropped above)
        qy_all = sin_t[:, None] * dn + cos_t[:, None] * db
        surface = _seg_reduce(np.minimum, qy_all, ptr, np.inf)[pk, ps]
    else:
        surface = min_cx

    # Antipodal labelling on the closing points only (normals in the hand frame).
    ny = crep(sin_t[pk]) * nn[c_pt] + crep(cos_t[pk]) * nb[c_pt]
    cos_fc = np.cos(np.deg2rad(config.friction_cone_deg))
    ext = config.extremal_thresh
    lv = (-ny > cos_fc) & (c_qy < crep(min_cy + ext))
    rv = (ny > cos_fc) & (c_qy > crep(max_cy - ext))
    weight = np.ones(len(ci), np.int64)
    if config.quirk_duplicate_first_neighbor:
        c_seg = seg[c_pt]
        own = pos[c_pt] == grid.inverse[samples][c_seg]
        weight[own] += (n_all - n_crop)[c_seg[own]]
    lptr, rptr = _group_ptr(c_pair[lv], P), _group_ptr(c_pair[rv], P)
    any_l, any_r = lptr[1:] > lptr[:-1], rptr[1:] > rptr[:-1]
    half = any_l | any_r

    def box(v):
        vl, vr = v[lv], v[rv]
        hi = np.minimum(_seg_reduce(np.maximum, vl, lptr, -np.inf), _seg_reduce(np.maximum, vr, rptr, -np.inf))
        lo = np.maximum(_seg_reduce(np.minimum, vl, lptr, np.inf), _seg_reduce(np.minimum, vr, rptr, np.inf))
        return crep(lo), crep(hi)

    x_lo, x_hi = box(c_qx)
    z_lo, z_hi = box(c_qz)
    in_box = (c_qx >= x_lo) & (c_qx <= x_hi) & (c_qz >= z_lo) & (c_qz <= z_hi)
    n_l = np.bincount(c_pair[lv & in_box], weights=weight[lv & in_box], minlength=P)
    n_r = np.bincount(c_pair[rv & in_box], weights=weight[rv & in_box], minlength=P)
    full = any_l & any_r & (n_l >= config.min_viable) & (n_r >= config.min_viable)

    for key, val in (("valid", valid), ("idx", idx), ("top", top), ("center", (left + right) / 2),
                     ("surface", surface), ("gpg_width_raw", max_cx - min_cx), ("object_width", max_cy - min_cy),
                     ("half", half), ("full", full)):
        res[key][pk, ps] = val
    return res


def search_hands_reference(grid: CellGrid, samples, normal, binormal, axis, n_all, config: GPGConfig) -> dict:
    """NumPy reference of :func:`~gtg_data.candidates.hand_search.search_hands`: `_search_chunk` over
    chunks of `config.chunk_samples` samples, concatenated into (K, S) arrays."""
    cs = int(config.chunk_samples)
    parts = [_search_chunk(grid, samples[a:a + cs], normal[a:a + cs], binormal[a:a + cs], axis[a:a + cs],
                           n_all[a:a + cs], config) for a in range(0, len(samples), cs)]
    return {k: np.concatenate([p[k] for p in parts], axis=1) for k in parts[0]}


def generate_gpg(cloud: PreparedCloud, config: GPGConfig = GPGConfig(), *, seed=0, source: int = SOURCE_RAW,
                 sample_indices: np.ndarray | None = None, table_pose: np.ndarray | None = None,
                 K: np.ndarray | None = None, workspace_mask: np.ndarray | None = None) -> CandidateSet:
    """GPG candidates on a prepared cloud, in GraspNet form (score 0, object id -1) with provenance.

    Samples are `num_samples` indices drawn uniformly without replacement (all points if fewer), seeded by
    `seed` (int or numpy Generator), where config.sample_on says (candidates.sampling.gpg_samples: with
    "objects", off the table plane given by `table_pose` T_table<-camera or fitted, and inside the
    workspace mask when `K` and `workspace_mask` of a depth frame are given), unless `sample_indices` are
    given. Order: sample draw order, then orientation.
    """
    extra = dict(GPG_EXTRA)
    if not isinstance(cloud, PreparedCloud):
        raise ValueError("generate_gpg expects a PreparedCloud (use prepare_cloud first)")
    n_pts = len(cloud)
    if n_pts < config.min_frame_neighbors:
        log.warning("generate_gpg: cloud has %d points, fewer than min_frame_neighbors=%d; no candidates",
                    n_pts, config.min_frame_neighbors)
        return CandidateSet.empty(extra)
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    if sample_indices is None:
        from gtg_data.candidates.sampling import gpg_samples

        samples = gpg_samples(cloud.points, config, rng, table_pose=table_pose, K=K, workspace_mask=workspace_mask)
    else:
        samples = np.asarray(sample_indices, np.int64).reshape(-1)
        if samples.size and (samples.min() < 0 or samples.max() >= n_pts):
            raise ValueError(f"sample_indices must lie in [0, {n_pts}), got range [{samples.min()}, {samples.max()}]")
    normal, binormal, axis, ok = local_frames(cloud, samples, config)
    if not ok.all():
        log.debug("generate_gpg: %d samples with < %d frame neighbours skipped", int((~ok).sum()),
                  config.min_frame_neighbors)
    samples, normal, binormal, axis = samples[ok], normal[ok], binormal[ok], axis[ok]
    if len(samples) == 0:
        log.warning("generate_gpg: no sample has enough neighbours for a local frame; no candidates")
        return CandidateSet.empty(extra)

    grid = CellGrid(cloud.points, cloud.normals, config.hood_cell)
    if config.quirk_duplicate_first_neighbor:  # quirk 3 weighs the sample by its uncropped neighbourhood size
        from scipy.spatial import cKDTree

        n_all = cKDTree(cloud.points).query_ball_point(cloud.points[samples], config.hand_radius, return_length=True)
    else:
        n_all = np.zeros(len(samples), np.int64)
    r = search_hands(grid, samples, normal, binormal, axis, n_all, config)
    r = {k: np.asarray(v).T for k, v in r.items()}  # (K, S) -> (S, K) so the output is sample-major
    s_i, k_i = np.nonzero(r["valid"])
    H = hand_frames(normal[s_i], binormal[s_i], axis[s_i], config.angles[k_i], paired=True)
    cat = dict(sample=samples[s_i], k=k_i, H=H, **{k: v[s_i, k_i] for k, v in r.items()})
    if len(cat["sample"]) == 0:
        log.info("generate_gpg: no feasible candidate among %d samples", len(samples))
        return CandidateSet.empty(extra)

    H = cat["H"]
    approach = H[:, :, 0]
    local_top = np.stack([cat["top"], cat["center"], np.zeros_like(cat["top"])], axis=1)
    top_world = cloud.points[cat["sample"]] + np.einsum("nij,nj->ni", H, local_top)
    t = top_world - config.graspnet_depth * approach
    if config.width_mode == "gap":
        width = np.full(len(t), config.gap)
    elif config.width_mode == "object":
        width = np.minimum(cat["object_width"] + config.width_margin, config.gap)
    else:
        width = cat["gpg_width_raw"]
    grasps = GraspArray.from_components(H, t, width, depths=config.graspnet_depth,
                                        heights=config.graspnet_height, scores=0.0, object_ids=-1)
    prov = empty_provenance(extra)
    prov.update(
        sample_index=cat["sample"], orientation_index=cat["k"], source=np.full(len(t), source),
        antipodal_half=cat["half"], antipodal_full=cat["full"], gpg_width_raw=cat["gpg_width_raw"],
        object_width=cat["object_width"], placement_index=cat["idx"], top=cat["top"], surface=cat["surface"],
    )
    for k, dt in extra.items():
        prov[k] = np.asarray(prov[k]).astype(dt)
    return CandidateSet(grasps, prov)
