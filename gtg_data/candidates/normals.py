"""Radius-PCA surface normals of a cloud (compiled), equal bit for bit to Open3D's ``estimate_normals``.

GPG estimates one normal per point from the covariance of every point within ``radius`` (3 cm) of it
(gpg.md §2). The compiled pass buckets the cloud in a dense grid of cells of side ``radius / 2``
(:func:`normals_grid`), reads for each point only the cells its sphere can reach, and then follows Open3D's
radius estimation (``KDTreeSearchParamRadius``, fast normal computation) step by step, in float64 without
fastmath:

- the neighbours are the points with squared distance ``((dx^2 + dy^2) + dz^2) < radius^2`` (strict,
  as nanoflann's radius search), the point itself included, in increasing distance (ties: in the grid's order);
- fewer than 3 neighbours give the identity covariance, otherwise the covariance is the
  ``E[p p^T] - E[p] E[p]^T`` of the running sums (x, y, z, xx, xy, xz, yy, yz, zz) in that order;
- the normal is the eigenvector of the smallest eigenvalue by the closed-form symmetric 3x3 solver
  (D. Eberly, "A Robust Eigensolver for 3x3 Symmetric Matrices", geometrictools.com), which Open3D
  uses for ``fast_normal_computation``; a zero covariance gives (0, 0, 1) like a zero normal there.

Only the order of two distinct neighbours at exactly the same float64 distance is the KD-tree's own
(nanoflann sorts by distance alone); the pass flags such points and takes their neighbour order from
Open3D's KD-tree (``KDTreeFlann.search_radius_vector_3d``, the search ``estimate_normals`` runs), or,
when they are very many (noise-free renders of planes; a probe of every 32nd point tells first), uses
Open3D's whole-cloud estimate. The normals
are therefore Open3D's bit for bit; :func:`open3d_normals` is the reference the tests compare with.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gtg_data.geometry import column_bounds
from gtg_data.jit import kernel, parallel_kernel, prange
from gtg_data.open3d_import import load_open3d

_TWO_THIRDS_PI = 2.09439510239319549
# Points whose neighbours include two distinct points at exactly the same distance take their order from
# Open3D's KD-tree, one query each, up to this many (or this fraction of the cloud); beyond, Open3D's
# whole-cloud estimate is used.
TIE_LIST_MAX = 2000
TIE_LIST_FRACTION = 0.02
# Most cells of the dense search grid (its prefix count: 4 bytes a cell); larger extents use a sorted key list.
MAX_GRID_CELLS = 1 << 23


def open3d_normals(points: np.ndarray, radius: float) -> np.ndarray:
    """Reference: Open3D's radius normals (unoriented, as ``PointCloud.estimate_normals`` leaves them)."""
    o3d = load_open3d()

    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, np.float64)))
    pcd.estimate_normals(o3d.geometry.KDTreeSearchParamRadius(radius))
    return np.asarray(pcd.normals).copy()


@dataclass(frozen=True, eq=False)
class RadiusNormals:
    """The radius normals of one cloud, kept so that a similar cloud can reuse them (:func:`radius_normals_of`).

    `reusable` flags the rows whose normal depends on the set of neighbour coordinates alone (computed by the
    compiled pass, no distance tie): any cloud holding exactly the same points within the radius of such a
    point has the same normal and count there.
    """

    points: np.ndarray
    radius: float
    normals: np.ndarray
    counts: np.ndarray
    reusable: np.ndarray


def radius_normals(points: np.ndarray, radius: float, min_neighbors: int = 3):
    """Unoriented radius-PCA normals (N, 3) and the neighbour counts within ``radius`` (N,).

    ``counts[i]`` is the number of points p (itself included) with ``sqrt(|p - p_i|^2) <= radius``, the
    test a KD-tree's k-th-neighbour distance makes (used to drop points with too few neighbours).
    """
    r = radius_normals_of(points, radius)
    return r.normals, r.counts


def radius_normals_of(points: np.ndarray, radius: float, *, previous: RadiusNormals | None = None) -> RadiusNormals:
    """:func:`radius_normals` as a :class:`RadiusNormals`, reusing `previous` (another cloud's) where exact.

    With `previous` (e.g. the raw cloud's normals, for the inpainted cloud of the same frame: the two share
    most voxels), a point keeps the previous normal and count when it is a point of the previous cloud
    (same coordinates, bit for bit), that normal was reusable, and no point within the radius differs
    between the two clouds (none added, none removed): then its neighbourhood, and so its sorted neighbour
    list, is the same. Only the other points run the estimation. Clouds with repeated points reuse nothing.
    """
    pts = np.ascontiguousarray(points, np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3), got {pts.shape}")
    radius = float(radius)
    if not (np.isfinite(radius) and radius > 0):
        raise ValueError(f"normal radius must be > 0, got {radius}")
    n = len(pts)
    if n == 0:
        return RadiusNormals(pts.reshape(0, 3), radius, np.zeros((0, 3)), np.zeros(0, np.int64), np.zeros(0, bool))
    if not np.isfinite(pts).all():
        raise ValueError("radius_normals: points must be finite")
    order, sijk, starts, keys, dims, lo, cell, m = normals_grid(pts, radius)
    spts = np.ascontiguousarray(pts[order])
    margin = 1e-6 * cell + 1e-12 * float(np.abs(pts).max())  # far above the rounding of the cell assignment
    le_r2 = sqrt_le_bound(radius)
    grid = (sijk, starts, keys, dims, lo, cell, m, margin, radius * radius, le_r2)
    reused = _reusable_rows(pts, radius, le_r2, previous)
    if reused is None:
        todo = np.arange(n)  # sorted positions to estimate
    else:
        todo = np.flatnonzero(reused[0][order] < 0)
    tie_limit = max(TIE_LIST_MAX, TIE_LIST_FRACTION * n)
    # A probe of every 32nd point first: where distance ties are everywhere (noise-free renders of planes)
    # Open3D's own whole-cloud pass is the faster exact route, and the compiled pass only counts.
    probe = todo[::32]
    _, _, probe_ties = _normals_kernel(spts, probe, np.arange(len(probe)), len(probe), *grid, False)
    if len(probe) and probe_ties.mean() * len(todo) > 2 * tie_limit:
        counts = _normals_kernel(spts, np.arange(n), order, n, *grid, True)[1]
        return RadiusNormals(pts, radius, open3d_normals(pts, radius), counts, np.zeros(n, bool))
    normals, counts, ties = _normals_kernel(spts, todo, order[todo], n, *grid, False)
    reusable = ~ties
    if reused is not None:
        src, prev = reused
        keep = np.flatnonzero(src >= 0)
        normals[keep] = prev.normals[src[keep]]
        counts[keep] = prev.counts[src[keep]]
    tied = np.flatnonzero(ties)
    if len(tied) > tie_limit:
        return RadiusNormals(pts, radius, open3d_normals(pts, radius), counts, np.zeros(n, bool))
    if len(tied):
        normals[tied] = _tied_normals(pts, tied, radius)
    return RadiusNormals(pts, radius, normals, counts, reusable)


def _reusable_rows(pts: np.ndarray, radius: float, le_r2: float, previous: RadiusNormals | None):
    """(src, previous): per row of `pts`, the row of `previous` whose normal and count it keeps, or -1."""
    if previous is None or previous.radius != radius or len(previous.points) == 0 or not previous.reusable.any():
        return None
    prev_pts = np.ascontiguousarray(previous.points, np.float64)
    src, matched_prev, dup = _match_rows(prev_pts.view(np.int64), pts.view(np.int64))
    if dup:
        return None
    changed = np.concatenate([pts[src < 0], prev_pts[~matched_prev]])  # added and removed points
    cand = np.flatnonzero(src >= 0)
    cand = cand[previous.reusable[src[cand]]]
    if len(changed):
        # a changed point within reach (the neighbour test d2 < r^2 and the count's d2 <= le_r2) spoils reuse
        reach2 = max(radius * radius, le_r2) * (1 + 1e-9)
        corder, _, cstarts, ckeys, cdims, clo, ccell, cm = normals_grid(changed, radius)
        near = _near_any(np.ascontiguousarray(changed[corder]), cstarts, ckeys, cdims, clo, ccell, cm,
                         np.ascontiguousarray(pts[cand]), reach2)
        cand = cand[~near]
    out = np.full(len(pts), -1, np.int64)
    out[cand] = src[cand]
    return out, previous


@kernel
def _match_rows(prev_bits, bits):
    """Rows of `bits` equal (all three int64 bit patterns) to a row of `prev_bits`: (src (N,) or -1, matched
    (M,) bool per previous row, whether either array repeats a row). An open-addressing hash of the rows."""
    m = prev_bits.shape[0]
    n = bits.shape[0]
    size = 1
    while size < 2 * m + 2:
        size *= 2
    mask = size - 1
    table = np.full(size, -1, np.int64)
    src = np.full(n, -1, np.int64)
    matched = np.zeros(m, np.bool_)
    for i in range(m):
        h = _row_hash(prev_bits[i, 0], prev_bits[i, 1], prev_bits[i, 2]) & mask
        while table[h] >= 0:
            t = table[h]
            if prev_bits[t, 0] == prev_bits[i, 0] and prev_bits[t, 1] == prev_bits[i, 1] \
                    and prev_bits[t, 2] == prev_bits[i, 2]:
                return src, matched, True
            h = (h + 1) & mask
        table[h] = i
    for i in range(n):
        h = _row_hash(bits[i, 0], bits[i, 1], bits[i, 2]) & mask
        while table[h] >= 0:
            t = table[h]
            if prev_bits[t, 0] == bits[i, 0] and prev_bits[t, 1] == bits[i, 1] and prev_bits[t, 2] == bits[i, 2]:
                if matched[t]:
                    return src, matched, True  # a repeated row of `bits`
                matched[t] = True
                src[i] = t
                break
            h = (h + 1) & mask
    return src, matched, False


@kernel
def _row_hash(a, b, c):
    """A 64-bit mix of three int64 bit patterns (for :func:`_match_rows`)."""
    h = np.uint64(a) * np.uint64(0x9E3779B97F4A7C15)
    h ^= np.uint64(b) + np.uint64(0x632BE59BD9B4E019) + (h << np.uint64(6)) + (h >> np.uint64(2))
    h *= np.uint64(0xBF58476D1CE4E5B9)
    h ^= np.uint64(c) + np.uint64(0x94D049BB133111EB) + (h << np.uint64(6)) + (h >> np.uint64(2))
    h ^= h >> np.uint64(31)
    return np.int64(h >> np.uint64(1))


@parallel_kernel
def _near_any(spts, starts, keys, dims, lo, cell, m, q, reach2):
    """(Q,) bool: some point of the grid (:func:`normals_grid` of `spts`) within squared distance `reach2`
    (<= (m - 1) cells) of each query."""
    nq = q.shape[0]
    out = np.zeros(nq, np.bool_)
    for o in prange(nq):
        qx, qy, qz = q[o, 0], q[o, 1], q[o, 2]
        ci = np.int64(np.floor((qx - lo[0]) / cell)) + m
        cj = np.int64(np.floor((qy - lo[1]) / cell)) + m
        ck = np.int64(np.floor((qz - lo[2]) / cell)) + m
        if ci < 0 or cj < 0 or ck < 0 or ci >= dims[0] or cj >= dims[1] or ck >= dims[2]:
            continue  # more than m cells from every point of the grid
        k0 = max(ck - m, 0)
        k1 = min(ck + m, dims[2] - 1)
        found = False
        for i in range(max(ci - m, 0), min(ci + m, dims[0] - 1) + 1):
            for j in range(max(cj - m, 0), min(cj + m, dims[1] - 1) + 1):
                base = (i * dims[1] + j) * dims[2]
                for t in range(_run_start(starts, keys, base + k0), _run_start(starts, keys, base + k1 + 1)):
                    dx = qx - spts[t, 0]
                    dy = qy - spts[t, 1]
                    dz = qz - spts[t, 2]
                    if dx * dx + dy * dy + dz * dz <= reach2:
                        found = True
                        break
                if found:
                    break
            if found:
                break
        out[o] = found
    return out


def _tied_normals(pts: np.ndarray, rows: np.ndarray, radius: float) -> np.ndarray:
    """Normals of `rows` with the neighbour order of Open3D's own KD-tree (ties kept in its order)."""
    o3d = load_open3d()

    tree = o3d.geometry.KDTreeFlann(o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts)))
    lists = [np.asarray(tree.search_radius_vector_3d(pts[i], radius)[1], np.int64) for i in rows]
    ptr = np.zeros(len(rows) + 1, np.int64)
    np.cumsum([len(x) for x in lists], out=ptr[1:])
    return _normals_of_lists(pts, np.concatenate(lists), ptr)


def sqrt_le_bound(radius: float) -> float:
    """The largest float64 t with sqrt(t) <= radius (sqrt is correctly rounded, so monotone)."""
    t = radius * radius
    while np.sqrt(t) > radius:
        t = np.nextafter(t, -np.inf)
    while np.sqrt(np.nextafter(t, np.inf)) <= radius:
        t = np.nextafter(t, np.inf)
    return float(t)


@kernel
def _eigenvector0(a00, a01, a02, a11, a12, a22, eval0):
    """Unit eigenvector of eigenvalue eval0 (largest cross product of the rows of A - eval0 I)."""
    r0x, r0y, r0z = a00 - eval0, a01, a02
    r1x, r1y, r1z = a01, a11 - eval0, a12
    r2x, r2y, r2z = a02, a12, a22 - eval0
    c01x, c01y, c01z = r0y * r1z - r0z * r1y, r0z * r1x - r0x * r1z, r0x * r1y - r0y * r1x
    c02x, c02y, c02z = r0y * r2z - r0z * r2y, r0z * r2x - r0x * r2z, r0x * r2y - r0y * r2x
    c12x, c12y, c12z = r1y * r2z - r1z * r2y, r1z * r2x - r1x * r2z, r1x * r2y - r1y * r2x
    d0 = c01x * c01x + c01y * c01y + c01z * c01z
    d1 = c02x * c02x + c02y * c02y + c02z * c02z
    d2 = c12x * c12x + c12y * c12y + c12z * c12z
    dmax = d0
    imax = 0
    if d1 > dmax:
        dmax = d1
        imax = 1
    if d2 > dmax:
        imax = 2
    if imax == 0:
        s = np.sqrt(d0)
        return c01x / s, c01y / s, c01z / s
    if imax == 1:
        s = np.sqrt(d1)
        return c02x / s, c02y / s, c02z / s
    s = np.sqrt(d2)
    return c12x / s, c12y / s, c12z / s


@kernel
def _eigenvector1(a00, a01, a02, a11, a12, a22, e0, e1, e2, eval1):
    """Unit eigenvector of eval1, orthogonal to the eigenvector (e0, e1, e2), in the plane (U, V) normal to it."""
    if abs(e0) > abs(e1):
        inv = 1.0 / np.sqrt(e0 * e0 + e2 * e2)
        ux, uy, uz = -e2 * inv, 0.0, e0 * inv
    else:
        inv = 1.0 / np.sqrt(e1 * e1 + e2 * e2)
        ux, uy, uz = 0.0, e2 * inv, -e1 * inv
    vx, vy, vz = e1 * uz - e2 * uy, e2 * ux - e0 * uz, e0 * uy - e1 * ux
    aux = a00 * ux + a01 * uy + a02 * uz
    auy = a01 * ux + a11 * uy + a12 * uz
    auz = a02 * ux + a12 * uy + a22 * uz
    avx = a00 * vx + a01 * vy + a02 * vz
    avy = a01 * vx + a11 * vy + a12 * vz
    avz = a02 * vx + a12 * vy + a22 * vz
    m00 = ux * aux + uy * auy + uz * auz - eval1
    m01 = ux * avx + uy * avy + uz * avz
    m11 = vx * avx + vy * avy + vz * avz - eval1
    am00, am01, am11 = abs(m00), abs(m01), abs(m11)
    if am00 >= am11:
        if max(am00, am01) > 0:
            if am00 >= am01:
                m01 /= m00
                m00 = 1.0 / np.sqrt(1.0 + m01 * m01)
                m01 *= m00
            else:
                m00 /= m01
                m01 = 1.0 / np.sqrt(1.0 + m00 * m00)
                m00 *= m01
            return m01 * ux - m00 * vx, m01 * uy - m00 * vy, m01 * uz - m00 * vz
        return ux, uy, uz
    if max(am11, am01) > 0:
        if am11 >= am01:
            m01 /= m11
            m11 = 1.0 / np.sqrt(1.0 + m01 * m01)
            m01 *= m11
        else:
            m11 /= m01
            m01 = 1.0 / np.sqrt(1.0 + m11 * m11)
            m11 *= m01
        return m11 * ux - m01 * vx, m11 * uy - m01 * vy, m11 * uz - m01 * vz
    return ux, uy, uz


@kernel
def _smallest_eigenvector(c00, c01, c02, c11, c12, c22):
    """Eigenvector of the smallest eigenvalue of a symmetric 3x3 matrix (closed form, scaled by its max entry)."""
    mx = max(c00, c01, c02, c11, c12, c22)
    if mx == 0:
        return 0.0, 0.0, 0.0
    a00, a01, a02, a11, a12, a22 = c00 / mx, c01 / mx, c02 / mx, c11 / mx, c12 / mx, c22 / mx
    norm = a01 * a01 + a02 * a02 + a12 * a12
    if norm > 0:
        q = (a00 + a11 + a22) / 3
        b00, b11, b22 = a00 - q, a11 - q, a22 - q
        p = np.sqrt((b00 * b00 + b11 * b11 + b22 * b22 + norm * 2) / 6)
        d00 = b11 * b22 - a12 * a12
        d01 = a01 * b22 - a12 * a02
        d02 = a01 * a12 - b11 * a02
        det = (b00 * d00 - a01 * d01 + a02 * d02) / (p * p * p)
        half_det = min(max(det * 0.5, -1.0), 1.0)
        angle = np.arccos(half_det) / 3.0
        beta2 = np.cos(angle) * 2
        beta0 = np.cos(angle + _TWO_THIRDS_PI) * 2
        beta1 = -(beta0 + beta2)
        ev0, ev1, ev2 = q + p * beta0, q + p * beta1, q + p * beta2
        if half_det >= 0:
            x2, y2, z2 = _eigenvector0(a00, a01, a02, a11, a12, a22, ev2)
            if ev2 < ev0 and ev2 < ev1:
                return x2, y2, z2
            x1, y1, z1 = _eigenvector1(a00, a01, a02, a11, a12, a22, x2, y2, z2, ev1)
            if ev1 < ev0 and ev1 < ev2:
                return x1, y1, z1
            return y1 * z2 - z1 * y2, z1 * x2 - x1 * z2, x1 * y2 - y1 * x2
        x0, y0, z0 = _eigenvector0(a00, a01, a02, a11, a12, a22, ev0)
        if ev0 < ev1 and ev0 < ev2:
            return x0, y0, z0
        x1, y1, z1 = _eigenvector1(a00, a01, a02, a11, a12, a22, x0, y0, z0, ev1)
        if ev1 < ev0 and ev1 < ev2:
            return x1, y1, z1
        return y0 * z1 - z0 * y1, z0 * x1 - x0 * z1, x0 * y1 - y0 * x1
    # diagonal matrix: the axis of the smallest diagonal entry (compared after scaling back, as Open3D does)
    b00, b11, b22 = a00 * mx, a11 * mx, a22 * mx
    if b00 < b11 and b00 < b22:
        return 1.0, 0.0, 0.0
    if b11 < b00 and b11 < b22:
        return 0.0, 1.0, 0.0
    return 0.0, 0.0, 1.0


@kernel
def _bucket_order(d2, bid, k, nb, heads, out_d2, out_i):
    """`d2[:k]` and their positions sorted by increasing `d2` into `out_d2`, `out_i`; ties keep their given order.

    A stable bucket sort: `bid` holds each value's bucket (monotone in the value, `nb` buckets uniform in
    d2) and ``heads[1:nb + 1]`` the bucket sizes on entry; one scatter, then a stable insertion pass over the
    whole array fixes the order inside buckets. Linear on average (the d2 of points on a surface patch are
    close to uniform), where a comparison sort of the few hundred neighbours would dominate the estimation.
    """
    heads[0] = 0
    for b in range(nb):
        heads[b + 1] += heads[b]
    for t in range(k):  # stable scatter; heads[b] ends at bucket b's end
        b = bid[t]
        u = heads[b]
        out_d2[u] = d2[t]
        out_i[u] = t
        heads[b] = u + 1
    for u in range(1, k):  # values only move within their bucket: strictly greater ones are shifted
        v = out_d2[u]
        if v < out_d2[u - 1]:
            j = out_i[u]
            w = u - 1
            while w >= 0 and out_d2[w] > v:
                out_d2[w + 1] = out_d2[w]
                out_i[w + 1] = out_i[w]
                w -= 1
            out_d2[w + 1] = v
            out_i[w + 1] = j


@kernel
def _normal_of_cumulants(sx, sy, sz, sxx, sxy, sxz, syy, syz, szz, k):
    """Open3D's normal from the running sums of k >= 3 neighbours (means, covariance, closed-form eigenvector)."""
    f = float(k)
    sx /= f
    sy /= f
    sz /= f
    sxx /= f
    sxy /= f
    sxz /= f
    syy /= f
    syz /= f
    szz /= f
    x0, y0, z0 = _smallest_eigenvector(sxx - sx * sx, sxy - sx * sy, sxz - sx * sz,
                                       syy - sy * sy, syz - sy * sz, szz - sz * sz)
    if x0 == 0.0 and y0 == 0.0 and z0 == 0.0:
        return 0.0, 0.0, 1.0
    return x0, y0, z0


@kernel
def _ordered_normal_xyz(xs, ys, zs, perm, k):
    """Open3D's normal of the neighbours (xs, ys, zs)[perm[:k]] summed in that order (k >= 3)."""
    sx = sy = sz = sxx = sxy = sxz = syy = syz = szz = 0.0
    for u in range(k):
        t = perm[u]
        x, y, z = xs[t], ys[t], zs[t]
        sx += x
        sy += y
        sz += z
        sxx += x * x
        sxy += x * y
        sxz += x * z
        syy += y * y
        syz += y * z
        szz += z * z
    return _normal_of_cumulants(sx, sy, sz, sxx, sxy, sxz, syy, syz, szz, k)


@parallel_kernel
def _normals_of_lists(pts, flat, ptr):
    """Normals of given ordered neighbour lists (CSR): the exact path for points with distance ties."""
    n = ptr.shape[0] - 1
    out = np.empty((n, 3))
    xs, ys, zs = pts[:, 0], pts[:, 1], pts[:, 2]
    for i in prange(n):
        k = ptr[i + 1] - ptr[i]
        if k < 3:
            out[i, 0], out[i, 1], out[i, 2] = _smallest_eigenvector(1.0, 0.0, 0.0, 1.0, 0.0, 1.0)
        else:
            out[i, 0], out[i, 1], out[i, 2] = _ordered_normal_xyz(xs, ys, zs, flat[ptr[i]:ptr[i + 1]], k)
    return out


def normals_grid(pts: np.ndarray, radius: float, *, max_cells: int | None = None):
    """The cloud bucketed in a grid of cubic cells of side radius / 2 for the radius search of :func:`_normals_kernel`.

    The grid is padded by `m` = ceil(radius / cell) + 1 empty layers each side, so a point's neighbours lie
    in the (2m+1)^3 cells around its own. Returns (order, sorted ijk, starts, keys, dims, lo, cell, m):
    `order` sorts the points by cell key (i * dims[1] + j) * dims[2] + k. When the padded grid has at most
    `max_cells` cells, `starts` is a dense prefix count (the points of cells key0..key1 are the sorted
    positions ``starts[key0]:starts[key1 + 1]``, two lookups a run) and `keys` is empty; otherwise (a sparse,
    very large extent) `keys` holds the non-empty cells' keys, `starts` their starts (and the end), and a
    run costs two binary searches.
    """
    max_cells = MAX_GRID_CELLS if max_cells is None else int(max_cells)
    lo, hi = column_bounds(pts)
    extent = hi - lo
    cell = radius / 2
    m = int(np.ceil(radius / cell)) + 1
    dims = np.floor(extent / cell).astype(np.int64) + 1 + 2 * m
    if float(np.prod(dims.astype(np.float64))) >= 2.0**62:
        raise ValueError(f"radius_normals: the cloud's extent {extent.tolist()} is too large for radius {radius}")
    ijk = np.floor((pts - lo) / cell).astype(np.int64) + m
    key = (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]
    order = np.argsort(key, kind="stable").astype(np.int64)
    index = np.int32 if len(pts) < 2**31 else np.int64
    if float(np.prod(dims.astype(np.float64))) <= max_cells:
        starts = np.zeros(int(np.prod(dims)) + 1, index)
        np.cumsum(np.bincount(key, minlength=len(starts) - 1), out=starts[1:])
        keys = np.zeros(0, np.int64)
    else:
        sk = key[order]
        first = np.flatnonzero(np.r_[True, sk[1:] != sk[:-1]])
        keys = np.ascontiguousarray(sk[first])
        starts = np.r_[first, len(sk)].astype(index)
    return order, np.ascontiguousarray(ijk[order]), starts, keys, dims, lo, float(cell), m


@kernel
def _run_start(starts, keys, key):
    """Sorted position of the first point in a cell with key >= `key` (dense prefix or sparse key list)."""
    if keys.shape[0] == 0:
        return starts[key]
    return starts[np.searchsorted(keys, key)]


@parallel_kernel
def _normals_kernel(spts, sel, out_rows, n_out, sijk, starts, keys, dims, lo, cell, m, margin, r2, le_r2,
                    counts_only):
    """One normal per point from its radius neighbours, found in the cell grid of :func:`normals_grid`.

    Works on the cloud sorted by cell (`spts`, `sijk`), so a point's candidate neighbours are a few
    contiguous runs of memory: of the (2m+1)^2 cell columns around the point, those whose gap to it (less
    `margin`, far above the rounding of the cell assignment) already exceeds the radius are skipped, and in
    the others only the cells the sphere can reach along z are read. The candidates inside the radius are
    copied to per-thread buffers, ordered by distance (a stable bucket sort) and summed from there.
    Processes the sorted positions `sel` and writes the results of ``sel[o]`` at row ``out_rows[o]`` of
    (n_out,) outputs. `le_r2` is the largest float64 whose square root is <= radius: ``d2 <= le_r2`` is the
    test ``sqrt(d2) <= radius``. Returns (normals, counts, ties); `ties` flags points with two distinct
    neighbours at exactly the same distance. `counts_only`: the counts alone.
    """
    n = sel.shape[0]
    normals = np.zeros((n_out, 3))
    counts = np.empty(n_out, np.int64)
    ties = np.zeros(n_out, np.bool_)
    d1, d2_ = dims[1], dims[2]
    chunk = 64
    n_chunks = (n + chunk - 1) // chunk
    reach = le_r2 if le_r2 > r2 else r2
    for c in prange(n_chunks):
        cap = 1024
        bx = np.empty(cap)
        by = np.empty(cap)
        bz = np.empty(cap)
        bd = np.empty(cap)
        bi = np.empty(cap, np.int64)
        heads = np.empty(cap + 1, np.int64)
        sd = np.empty(cap)
        si = np.empty(cap, np.int64)
        for o in range(c * chunk, min(n, (c + 1) * chunk)):
            s = sel[o]
            qx, qy, qz = spts[s, 0], spts[s, 1], spts[s, 2]
            ci, cj, ck = sijk[s, 0], sijk[s, 1], sijk[s, 2]
            k = 0
            n_le = 0
            for di in range(-m, m + 1):
                i = ci + di
                gx = 0.0
                if di > 0:
                    gx = (lo[0] + (i - m) * cell) - qx - margin
                elif di < 0:
                    gx = qx - (lo[0] + (i - m + 1) * cell) - margin
                if gx < 0.0:
                    gx = 0.0
                gx2 = gx * gx
                if gx2 > reach:
                    continue
                for dj in range(-m, m + 1):
                    j = cj + dj
                    gy = 0.0
                    if dj > 0:
                        gy = (lo[1] + (j - m) * cell) - qy - margin
                    elif dj < 0:
                        gy = qy - (lo[1] + (j - m + 1) * cell) - margin
                    if gy < 0.0:
                        gy = 0.0
                    gxy = gx2 + gy * gy
                    if gxy > reach:
                        continue
                    h = np.sqrt(reach - gxy) + margin
                    k0 = np.int64(np.floor((qz - h - lo[2]) / cell)) + m
                    k1 = np.int64(np.floor((qz + h - lo[2]) / cell)) + m
                    if k0 < ck - m:
                        k0 = ck - m
                    if k1 > ck + m:
                        k1 = ck + m
                    if k1 < k0:
                        continue
                    base = (i * d1 + j) * d2_
                    a = _run_start(starts, keys, base + k0)
                    b = _run_start(starts, keys, base + k1 + 1)
                    if k + (b - a) > cap:  # grow the buffers (kept for the next points of the chunk)
                        cap = max(k + (b - a), 2 * cap)
                        bx = _grown(bx, k, cap)
                        by = _grown(by, k, cap)
                        bz = _grown(bz, k, cap)
                        bd = _grown(bd, k, cap)
                        bi = np.empty(cap, np.int64)
                        sd = np.empty(cap)
                        si = np.empty(cap, np.int64)
                    for t in range(a, b):  # branch-free: every candidate is written, kept ones advance k
                        px, py, pz = spts[t, 0], spts[t, 1], spts[t, 2]
                        dx = qx - px
                        dy = qy - py
                        dz = qz - pz
                        dd = dx * dx + dy * dy + dz * dz
                        n_le += np.int64(dd <= le_r2)
                        bx[k] = px
                        by[k] = py
                        bz[k] = pz
                        bd[k] = dd
                        k += np.int64(dd < r2)
            row = out_rows[o]
            counts[row] = n_le
            if counts_only:
                continue
            nb = max(16, 2 * k)  # buckets of the distance sort, uniform in d2 (few shared)
            if nb + 1 > heads.shape[0]:
                heads = np.empty(nb + 1, np.int64)
            heads[:nb + 1] = 0
            scale = nb / r2
            for u in range(k):
                b = min(np.int64(bd[u] * scale), nb - 1)
                bi[u] = b
                heads[b + 1] += 1
            if k < 3:  # Open3D: identity covariance
                normals[row, 0], normals[row, 1], normals[row, 2] = _smallest_eigenvector(1.0, 0.0, 0.0, 1.0, 0.0, 1.0)
                continue
            _bucket_order(bd, bi, k, nb, heads, sd, si)
            tie = False
            for u in range(1, k):
                if sd[u] == sd[u - 1]:
                    p, q = si[u], si[u - 1]
                    if bx[p] != bx[q] or by[p] != by[q] or bz[p] != bz[q]:
                        tie = True  # two distinct points at the same distance: the KD-tree's order decides
                        break
            ties[row] = tie
            normals[row, 0], normals[row, 1], normals[row, 2] = _ordered_normal_xyz(bx, by, bz, si, k)
    return normals, counts, ties


@kernel
def _grown(buf, keep, cap):
    """A buffer of `cap` entries holding the first `keep` entries of `buf`."""
    out = np.empty(cap, buf.dtype)
    out[:keep] = buf[:keep]
    return out
