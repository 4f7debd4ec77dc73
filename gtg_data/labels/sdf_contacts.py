"""Jaw contacts on a signed distance grid, as graspnetAPI's dex-net code finds them, vectorised over grasps.

What the official evaluator does for one collision-free grasp (graspnet.md §c.5), here for thousands at once:

- line of action (ParallelJawPtGrasp3D.create_line_of_action): n = max(3, int(2 * (w / res) / 2)) points
  per jaw, g1 = c - (w/2) axis towards +axis and g2 = c + (w/2) axis towards -axis, each over w/2;
- find_contact: walk the points; at the first point "on the surface" (|sdf| < res sqrt(2)/2) fit a
  quadratic through (i-1, i, i+1) ((0,1,2) at the start, the last three at the end), take the last real
  root in [0, 10] (else the vertex), reject the fit when |a| < 1e-10 (an exactly linear SDF: no contact),
  when |t| > 1, or when the next point's |sdf| is smaller (then keep walking);
- the SDF value: trilinear over the 8 corner cells, corners outside the grid count 0, coordinates in the last
  cell layer [dims - 1, dims) snapped to dims - 1 first; a point outside the grid takes the distance to the
  nearest of 1000 random surface cells plus that cell's value;
- the contact normal (Sdf3D.surface_normal): the 27 points coords + 1.5 * unit(dx, dy, dz), those on the
  surface, sorted by value; the normal is the last left-singular vector of the centred points; the contact
  is lost (no further search) if the contact point is not on the surface;
- force closure (PointGraspMetrics3D.force_closure, use_abs_value): alpha_i between the normal and the
  contact line, closure at mu iff both alpha_i <= arctan(mu), so mu_min = tan(max alpha).

Every quirk is a field of SdfContactConfig, the evaluator's behaviour by default.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gtg_data.config import non_content
from gtg_data.graspnet.sdf import SdfGrid
from gtg_data.jit import kernel
from gtg_data.labels.contacts import Contacts

OFF_GRID = ("surface_sample", "surface_all")

# dex-net's corner order of the 8 interpolants (Sdf3D.min_coords_x ...): bits (x, y, z) of each corner
_CORNERS = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0], [0, 1, 1], [1, 0, 1], [1, 1, 1]])


_CORNERS_K = _CORNERS.astype(np.int64)


def _normal_offsets(delta: float) -> np.ndarray:
    """The 27 offsets of Sdf3D.surface_normal in its loop order (dx outer, dz inner), nonzero ones of length delta."""
    d = np.array([-delta, 0.0, delta])
    X, Y, Z = np.meshgrid(d, d, d, indexing="ij")
    off = np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1)
    n = np.linalg.norm(off, axis=1, keepdims=True)
    return np.where(n > 0, delta * off / np.where(n > 0, n, 1.0), 0.0)


@dataclass(frozen=True, kw_only=True)
class SdfContactConfig:
    """The evaluator's contact search on an SDF (graspnetAPI 1.2.11 / dex-net); each quirk can be switched."""

    samples_per_cell: float = 2.0  # Grasp.samples_per_grid: n = int(samples_per_cell * (w / res) / 2) per jaw line
    min_samples: int = 3  # create_line_of_action: at least 3 points per line
    surface_factor: float = float(np.sqrt(2) / 2)  # "on the surface": |sdf| < res * surface_factor (Sdf3D.surface_thresh_)
    linear_threshold: float = 1e-10  # quirk §c.8.8: |quadratic coefficient| below this -> no contact; 0 keeps linear fits
    max_root: float = 10.0  # roots of the fitted quadratic accepted in [0, max_root] (find_zero_crossing_quadratic)
    fit_eps: float = 1.0  # a zero crossing farther than this (line parameter, grid units) from the first fit point is rejected
    next_smaller_rejects: bool = True  # the fit is rejected when the next point's |sdf| is smaller (find_contact)
    normal_delta: float = 1.5  # Sdf3D.surface_normal: offset radius in cells
    off_grid: str = "surface_sample"  # outside the grid: distance to the nearest of `off_grid_samples` random surface
    #                                   cells (+ its value), as Sdf3D does; "surface_all": over all surface cells
    off_grid_samples: int = 1000  # Sdf3D.surface_for_signed_val (drawn with replacement)
    off_grid_seed: int = 0  # the evaluator draws them unseeded; ours are drawn from this seed
    float32_points: bool = True  # points pass through float32 on every grid<->object transform (autolab_core PointCloud)
    snap_to_grid: bool = True  # coordinates in [dims - 1, dims) snap to dims - 1 before the trilinear lookup (Sdf3D)
    float32_poses: bool = True  # object poses are float32 matrices, the grasp centre enters the object frame through
    # their float32 inverse (eval_utils.parse_posevector / collision_detection); False: the exact float64 transform
    chunk: int = non_content(2048, why="memory: grasps per vectorised block")  # grasps per vectorised block

    def __post_init__(self):
        if self.off_grid not in OFF_GRID:
            raise ValueError(f"SdfContactConfig.off_grid must be one of {OFF_GRID}, got {self.off_grid!r}")
        if not self.samples_per_cell > 0 or int(self.min_samples) < 3:
            raise ValueError("SdfContactConfig: samples_per_cell must be > 0 and min_samples >= 3")
        if not self.surface_factor > 0 or not self.normal_delta > 0:
            raise ValueError("SdfContactConfig: surface_factor and normal_delta must be > 0")


@kernel
def _trilinear_at(data, x, y, z, snap):
    """The in-grid SDF value at grid coordinates (x, y, z) (0 <= x < nx, ...), as _trilinear_reference."""
    nx, ny, nz = data.shape
    if snap:
        x = min(x, float(nx - 1))
        y = min(y, float(ny - 1))
        z = min(z, float(nz - 1))
    lx, ly, lz = int(np.floor(x)), int(np.floor(y)), int(np.floor(z))
    acc = 0.0
    for k in range(8):
        px, py, pz = lx + _CORNERS_K[k, 0], ly + _CORNERS_K[k, 1], lz + _CORNERS_K[k, 2]
        w = ((1.0 - abs(px - x)) * (1.0 - abs(py - y))) * (1.0 - abs(pz - z))
        v = 0.0
        if px < nx and py < ny and pz < nz:
            v = data[px, py, pz]
        acc = acc + w * v
    return acc


@kernel
def _trilinear_kernel(data, coords, snap, out, oob):
    """SdfField.values' in-grid part: per point the 8 corners in dex-net's order, corners beyond the grid = 0.

    The same operations in the same order as `_trilinear_reference` (bit for bit); oob[i] marks points off the
    grid (left for the off-grid lookup)."""
    nx, ny, nz = data.shape
    for i in range(coords.shape[0]):
        x, y, z = coords[i, 0], coords[i, 1], coords[i, 2]
        finite = x == x and y == y and z == z
        if not finite or x < 0 or y < 0 or z < 0 or x >= nx or y >= ny or z >= nz:
            oob[i] = finite
            out[i] = 0.0
            continue
        oob[i] = False
        out[i] = _trilinear_at(data, x, y, z, snap)


@kernel
def _walk_kernel(starts, dirs, lengths, n_samples, f32, inv, inv_origin, data, snap, thresh, surf_lo, surf_hi,
                 res, min_surf_val, cand, cand_n):
    """find_contact's walk for L lines: the indices of the samples that may be on the surface, in order.

    The sample points are computed as find_contacts does (np.linspace, float32 round trip, to_grid). A sample
    in the grid is a candidate when |sdf| < thresh; one off the grid when the lower bound of its off-grid value
    (distance to the box of the sampled surface cells + their smallest value) is below thresh (its exact value
    is looked up by the caller). cand (L, K) receives the first K; cand_n[r] = K + 1 flags a line with more."""
    K = cand.shape[1]
    nx, ny, nz = data.shape
    g = np.empty(3)
    for r in range(starts.shape[0]):
        n = n_samples[r]
        step = lengths[r] / (n - 1)
        cnt = 0
        for j in range(n):
            t = lengths[r] if j == n - 1 else j * step
            for k in range(3):
                p = starts[r, k] + t * dirs[r, k]
                if f32:
                    p = np.float64(np.float32(p))
                g[k] = inv * p - inv_origin[k]
            x, y, z = g[0], g[1], g[2]
            if x < 0 or y < 0 or z < 0 or x >= nx or y >= ny or z >= nz:
                e2 = 0.0
                amax = 0.0
                for k in range(3):
                    e = max(surf_lo[k] - g[k], g[k] - surf_hi[k], 0.0)
                    e2 += e * e
                    amax = max(amax, abs(g[k]))
                maybe = res * (np.sqrt(e2) - 1e-6 * (1.0 + amax)) + min_surf_val < thresh
            else:
                maybe = abs(_trilinear_at(data, x, y, z, snap)) < thresh
            if maybe:
                if cnt == K:
                    cnt = K + 1
                    break
                cand[r, cnt] = j
                cnt += 1
        cand_n[r] = cnt




def _trilinear_reference(data: np.ndarray, c: np.ndarray, snap: bool) -> np.ndarray:
    """In-grid SDF values in NumPy (c: (K,3) grid coordinates inside the grid), the kernel's reference."""
    dims = np.asarray(data.shape, np.int64)
    ci = np.minimum(c, dims - 1) if snap else c
    lo = np.floor(ci).astype(np.int64)
    acc = np.zeros(len(ci))
    for bits in _CORNERS:  # the evaluator's corner order, so the sum rounds the same way
        p = lo + bits
        ok = np.all(p < dims, axis=1)
        pc = np.minimum(p, dims - 1)
        v = np.where(ok, data[pc[:, 0], pc[:, 1], pc[:, 2]], 0.0)
        w = np.prod(1.0 - np.abs(p - ci), axis=1)
        acc = acc + w * v
    return acc


class SdfField:
    """One object's SdfGrid with what the contact search needs: threshold, surface cells, off-grid lookup."""

    def __init__(self, grid: SdfGrid, config: SdfContactConfig = SdfContactConfig(), *, compiled: bool = True):
        from scipy.spatial import cKDTree

        self.compiled = compiled  # False: the NumPy reference of every lookup (tests)
        self.grid = grid
        self.config = config
        self.data = np.ascontiguousarray(grid.data, np.float64)
        self.dims = np.asarray(self.data.shape, np.int64)
        self.res = float(grid.resolution)
        self.origin = np.asarray(grid.origin, np.float64)
        self.thresh = self.res * config.surface_factor
        # the surface cells, their off-grid sample and its KD-tree depend only on the grid and these numbers:
        # built once per grid object (load_sdf caches grids per process), not once per frame's SceneModel
        key = (config.surface_factor, config.off_grid, int(config.off_grid_samples), config.off_grid_seed)
        cache = vars(grid).setdefault("_gtg_surface", {})
        if key not in cache:
            surf = np.argwhere(np.abs(self.data) < self.thresh)
            if len(surf) == 0:
                raise ValueError(f"{grid.source}: the SDF has no surface cells (|value| < {self.thresh:.3g} m)")
            if config.off_grid == "surface_sample":
                rng = np.random.default_rng(config.off_grid_seed)
                surf = surf[rng.choice(len(surf), int(config.off_grid_samples))]
            cache[key] = (surf, self.data[surf[:, 0], surf[:, 1], surf[:, 2]], cKDTree(surf.astype(np.float64)))
        self._surf, self._surf_val, self._tree = cache[key]
        self._surf_lo = self._surf.min(axis=0).astype(np.float64)  # box of the sampled cells (skip_far's bound)
        self._surf_hi = self._surf.max(axis=0).astype(np.float64)

    # -- transforms (autolab_core: PointCloud data is float32; the similarity transform runs in float64)
    def _f32(self, x: np.ndarray) -> np.ndarray:
        return np.asarray(x, np.float32).astype(np.float64) if self.config.float32_points else np.asarray(x, np.float64)

    def to_grid(self, p: np.ndarray) -> np.ndarray:
        inv = 1.0 / self.res
        return inv * self._f32(p) - inv * self.origin

    def to_object(self, x: np.ndarray) -> np.ndarray:
        return self.res * self._f32(x) + self.origin

    def values(self, coords: np.ndarray, *, skip_far: bool = False) -> np.ndarray:
        """SDF at grid coordinates (..., 3): trilinear in the grid (corners beyond it = 0), off-grid lookup outside.

        skip_far (compiled fields only): off-grid points that cannot be on the surface (a lower bound of their
        value, the distance to the box of the sampled surface cells plus their smallest value, is >= the surface
        threshold)
        get NaN instead of the nearest-surface-cell lookup; callers fill the few they read (fill_off_grid)."""
        c = np.asarray(coords, np.float64)
        shape = c.shape[:-1]
        c = c.reshape(-1, 3)
        if self.compiled:
            c = np.ascontiguousarray(c)
            out = np.empty(len(c))
            oob = np.empty(len(c), bool)
            _trilinear_kernel(self.data, c, bool(self.config.snap_to_grid), out, oob)
        else:
            out = np.empty(len(c))
            oob = np.any(c < 0, axis=1) | np.any(c >= self.dims, axis=1)
            inb = ~oob
            if inb.any():
                # Sdf3D._signed_distance snaps coordinates to [0, dims - 1] before interpolating: a point in the
                # last cell layer [dims - 1, dims) takes the values of the last grid plane, not a blend towards 0
                out[inb] = _trilinear_reference(self.data, c[inb], self.config.snap_to_grid)
        idx = np.nonzero(oob)[0]
        if len(idx) and skip_far and self.compiled:
            co = c[idx]
            e = np.maximum(np.maximum(self._surf_lo - co, co - self._surf_hi), 0.0)
            slack = 1e-6 * (1.0 + np.abs(co).max(axis=1))  # float32 rounding of the point in to_object
            bound = self.res * (np.sqrt((e * e).sum(axis=1)) - slack) + self._surf_val.min()
            far = bound >= self.thresh
            out[idx[far]] = np.nan
            idx = idx[~far]
        if len(idx):
            out[idx] = self._off_grid(c[idx])
        return out.reshape(shape)

    def _off_grid(self, co: np.ndarray) -> np.ndarray:
        """Sdf3D's value off the grid: distance to the nearest sampled surface cell plus that cell's value."""
        _, k = self._tree.query(co)
        s = self._surf[k]
        return np.linalg.norm(self.to_object(s) - self.to_object(co), axis=1) + self._surf_val[k]

    def fill_off_grid(self, coords: np.ndarray, vals: np.ndarray) -> np.ndarray:
        """vals with the NaN that values(skip_far=True) left replaced by the exact off-grid values."""
        bad = np.isnan(vals)
        if bad.any():
            vals = vals.copy()
            vals[bad] = self._off_grid(np.asarray(coords, np.float64)[bad])
        return vals


def _quadratic_zero(x1, y1, x2, y2, x3, y3, cfg: SdfContactConfig):
    """Sdf3D.find_zero_crossing_quadratic for K triples at once: (ok (K,), zero crossing (K,3) grid coords)."""
    d = x2 - x1
    v = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-300)
    nz = v != 0
    k = np.argmax(nz, axis=1)  # first nonzero component, as `[v != 0][0]`
    r = np.arange(len(v))
    vk = np.where(nz[r, k], v[r, k], 1.0)
    t2 = (x2 - x1)[r, k] / vk
    t3 = (x3 - x1)[r, k] / vk
    X = np.zeros((len(v), 3, 3))
    X[:, 0, 2] = 1.0
    X[:, 1] = np.stack([t2 * t2, t2, np.ones_like(t2)], axis=1)
    X[:, 2] = np.stack([t3 * t3, t3, np.ones_like(t3)], axis=1)
    det = np.linalg.det(X)
    good = nz[r, k] & (det != 0)
    w = np.zeros((len(v), 3))
    if good.any():
        w[good] = np.linalg.solve(X[good], np.stack([y1, y2, y3], axis=1)[good][..., None])[..., 0]
    a, b, c = w[:, 0], w[:, 1], w[:, 2]
    ok = good & (np.abs(a) >= cfg.linear_threshold)
    t = np.full(len(v), np.nan)
    idx = np.nonzero(ok & (a != 0))[0]
    if len(idx):
        A = np.zeros((len(idx), 2, 2))
        A[:, 0, 0] = -b[idx] / a[idx]
        A[:, 0, 1] = -c[idx] / a[idx]
        A[:, 1, 0] = 1.0
        roots = np.linalg.eigvals(A)  # np.roots: eigenvalues of the companion matrix, same order
        tz = c[idx] == 0  # np.roots drops a trailing zero coefficient and appends the root 0 last
        if tz.any():
            roots[tz, 0] = -b[idx][tz] / a[idx][tz]
            roots[tz, 1] = 0.0
        real = np.isreal(roots)
        rr = np.real(roots)
        acc = real & (rr >= 0) & (rr <= cfg.max_root)
        last = np.where(acc[:, 1], rr[:, 1], np.where(acc[:, 0], rr[:, 0], np.nan))
        vertex = -b[idx] / (2 * a[idx])
        t[idx] = np.where(np.isnan(last), vertex, last)
    lin = np.nonzero(ok & (a == 0) & (b != 0))[0]  # only with linear_threshold = 0: np.roots' single root
    if len(lin):
        r1 = -c[lin] / b[lin]
        t[lin] = np.where((r1 >= 0) & (r1 <= cfg.max_root), r1, np.nan)  # else the vertex, at infinity
    ok &= np.abs(np.nan_to_num(t, nan=np.inf)) <= cfg.fit_eps
    return ok, x1 + np.nan_to_num(t)[:, None] * v


_MAX_CANDIDATES = 16  # candidate samples per line the compiled walk hands over (more: the line goes the NumPy way)


def _line_points(field: SdfField, starts, dirs, lengths, n_samples, li, j) -> np.ndarray:
    """Grid coordinates of sample j of line li (arrays), computed exactly as find_contacts' dense form does."""
    step = lengths[li] / (n_samples[li] - 1)
    t = np.where(j == n_samples[li] - 1, lengths[li], j * step)
    return field.to_grid(starts[li] + t[:, None] * dirs[li])


def find_contacts(field: SdfField, starts: np.ndarray, dirs: np.ndarray, lengths: np.ndarray, n_samples: np.ndarray):
    """find_contact for L lines at once (object frame start, unit direction, length, samples per line).

    Returns (found (L,) bool, zero crossing (L,3) in grid coordinates). A compiled field walks the lines in a
    kernel that lists each line's possible surface samples; the fits run on those only (the same arithmetic as
    the dense NumPy form, which a reference field uses and lines with many candidates fall back to)."""
    if not field.compiled or len(starts) == 0:
        return _find_contacts_dense(field, starts, dirs, lengths, n_samples)
    cfg = field.config
    L = len(starts)
    starts = np.ascontiguousarray(starts, np.float64)
    dirs = np.ascontiguousarray(dirs, np.float64)
    lengths = np.ascontiguousarray(lengths, np.float64)
    n_samples = np.ascontiguousarray(n_samples, np.int64)
    inv = 1.0 / field.res
    cand = np.empty((L, _MAX_CANDIDATES), np.int64)
    cand_n = np.empty(L, np.int64)
    _walk_kernel(starts, dirs, lengths, n_samples, bool(cfg.float32_points), inv, inv * field.origin, field.data,
                 bool(cfg.snap_to_grid), field.thresh, field._surf_lo, field._surf_hi, field.res,
                 float(field._surf_val.min()), cand, cand_n)
    found = np.zeros(L, bool)
    pts = np.zeros((L, 3))
    over = cand_n > _MAX_CANDIDATES
    if over.any():
        idx = np.nonzero(over)[0]
        found[idx], pts[idx] = _find_contacts_dense(field, starts[idx], dirs[idx], lengths[idx], n_samples[idx])
    cand_n = np.where(over, 0, cand_n)
    # every candidate of every line fitted in one batch (each fit is independent of the others in its batch,
    # as in the dense form); a line's contact is its first accepted candidate
    li, rank = np.nonzero(np.arange(_MAX_CANDIDATES)[None, :] < cand_n[:, None])  # line-major, ranks in order
    if len(li) == 0:
        return found, pts
    acc, zc = _fit_candidates(field, starts, dirs, lengths, n_samples, li, cand[li, rank])
    li, zc = li[acc], zc[acc]
    uniq, pos = np.unique(li, return_index=True)
    found[uniq] = True
    pts[uniq] = zc[pos]
    return found, pts


def _fit_candidates(field: SdfField, starts, dirs, lengths, n_samples, li, si):
    """find_contact's test of sample si of line li (arrays): (accepted (K,), zero crossing (K,3) grid coords).

    The candidate's exact value decides whether it is on the surface (off-grid candidates were only possibly
    on it), then the quadratic fit through it and its neighbours and the next-point rule."""
    cfg = field.config
    s_on = field.values(_line_points(field, starts, dirs, lengths, n_samples, li, si))
    acc = np.abs(s_on) < field.thresh
    zc = np.zeros((len(li), 3))
    sel = np.nonzero(acc)[0]
    if len(sel) == 0:
        return acc, zc
    li, si = li[sel], si[sel]
    n = n_samples[li]
    first = si == 0
    lastp = si == n - 1
    i0 = np.where(first, 0, np.where(lastp, si - 2, si - 1))
    nxt = np.minimum(si + 1, n - 1)
    x = [_line_points(field, starts, dirs, lengths, n_samples, li, i) for i in (i0, i0 + 1, i0 + 2, nxt)]
    y = [field.values(xx) for xx in x]
    ok, z = _quadratic_zero(x[0], y[0], x[1], y[1], x[2], y[2], cfg)
    if cfg.next_smaller_rejects:
        ok &= lastp | (np.abs(y[3]) >= np.abs(s_on[sel]))
    acc[sel] = ok
    zc[sel] = z
    return acc, zc


def _find_contacts_dense(field: SdfField, starts, dirs, lengths, n_samples):
    """find_contacts in NumPy over all (line, sample) pairs at once: the reference form."""
    cfg = field.config
    L = len(starts)
    nmax = int(n_samples.max(initial=0))
    found = np.zeros(L, bool)
    pts = np.zeros((L, 3))
    if L == 0 or nmax == 0:
        return found, pts
    j = np.arange(nmax)
    valid = j[None, :] < n_samples[:, None]
    # np.linspace(0, length, n): step = length / (n - 1); t_j = j * step (last point exactly `length`)
    step = lengths / (n_samples - 1)
    t = j[None, :] * step[:, None]
    t = np.where(j[None, :] == (n_samples - 1)[:, None], lengths[:, None], t)
    p_obj = starts[:, None, :] + t[..., None] * dirs[:, None, :]
    g = field.to_grid(p_obj.reshape(-1, 3)).reshape(L, nmax, 3)
    g = np.where(valid[..., None], g, 0.0)
    s = field.values(g, skip_far=True)  # NaN: off the grid and not on the surface (filled below where read)
    on = valid & (np.abs(s) < field.thresh)
    li, si = np.nonzero(on)
    if len(li) == 0:
        return found, pts
    n = n_samples[li]
    first = si == 0
    lastp = si == n - 1
    i0 = np.where(first, 0, np.where(lastp, si - 2, si - 1))
    nxt = np.minimum(si + 1, n - 1)
    y = [field.fill_off_grid(g[li, i], s[li, i]) for i in (i0, i0 + 1, i0 + 2, nxt)]
    ok, zc = _quadratic_zero(g[li, i0], y[0], g[li, i0 + 1], y[1], g[li, i0 + 2], y[2], cfg)
    if cfg.next_smaller_rejects:
        ok &= lastp | (np.abs(y[3]) >= np.abs(s[li, si]))
    li, zc = li[ok], zc[ok]
    # first accepted sample of each line (nonzero() is in row-major order, so the first per line comes first)
    uniq, pos = np.unique(li, return_index=True)
    found[uniq] = True
    pts[uniq] = zc[pos]
    return found, pts


def surface_normals(field: SdfField, coords: np.ndarray):
    """Sdf3D.surface_normal at K grid points: (ok (K,), unit normal (K,3), grid = object orientation)."""
    cfg = field.config
    K = len(coords)
    normals = np.zeros((K, 3))
    if K == 0:
        return np.zeros(0, bool), normals
    v0 = field.values(coords, skip_far=True)
    ok = np.abs(v0) < field.thresh
    off = _normal_offsets(cfg.normal_delta)
    P = coords[:, None, :] + off[None]
    vals = field.values(P, skip_far=True)  # only values on the surface are read
    on = np.abs(vals) < field.thresh
    key = np.where(on, vals, np.inf)
    order = np.argsort(key, axis=1, kind="stable")  # X.sort(key=value): stable, surface points first
    m = on.sum(axis=1)
    for mm in np.unique(m[ok]):
        sel = np.nonzero(ok & (m == mm))[0]
        X = np.take_along_axis(P[sel], order[sel, :mm, None], axis=1)
        A = X - X.mean(axis=1, keepdims=True)
        U, _, _ = np.linalg.svd(np.transpose(A, (0, 2, 1)))
        normals[sel] = U[:, :, 2]
    return ok, normals


def sdf_jaws(field: SdfField, centers: np.ndarray, axes: np.ndarray, widths: np.ndarray) -> Contacts:
    """Both jaws of N grasps (object frame: contact-line centre, closing axis, width) on one object's SDF."""
    cfg = field.config
    c = np.asarray(centers, np.float64)
    a = np.asarray(axes, np.float64)
    a = a / np.maximum(np.linalg.norm(a, axis=1, keepdims=True), 1e-12)
    w = np.asarray(widths, np.float64)
    N = len(c)
    out = [np.zeros((N, 3)), np.zeros((N, 3)), np.zeros(N, bool), np.zeros((N, 3)), np.zeros((N, 3)), np.zeros(N, bool)]
    inv = 1.0 / field.res
    for s0 in range(0, N, max(int(cfg.chunk), 1)):
        sl = slice(s0, min(s0 + int(cfg.chunk), N))
        cc, aa, ww = c[sl], a[sl], w[sl]
        n = np.maximum(np.floor(cfg.samples_per_cell * (ww * inv) / 2).astype(np.int64), int(cfg.min_samples))
        half = ww / 2
        starts = np.concatenate([cc - half[:, None] * aa, cc + half[:, None] * aa])
        dirs = np.concatenate([aa, -aa])
        found, zc = find_contacts(field, starts, dirs, np.concatenate([half, half]), np.concatenate([n, n]))
        # the contact point in the object frame, and back to the grid for its normal (two float32 round trips)
        p_obj = field.to_object(zc)
        ok_n, nrm = surface_normals(field, field.to_grid(p_obj))
        hit = found & ok_n
        if cfg.float32_points:
            nrm = nrm.astype(np.float32).astype(np.float64)
        k = len(cc)
        out[0][sl], out[1][sl], out[2][sl] = p_obj[:k], nrm[:k], hit[:k]
        out[3][sl], out[4][sl], out[5][sl] = p_obj[k:], nrm[k:], hit[k:]
    return Contacts(**dict(zip(("p1", "n1", "hit1", "p2", "n2", "hit2"), out)))
