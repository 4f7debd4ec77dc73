"""Compiled kernels of the graph stage and the loader's densify (numba, gtg_data.jit).

Each kernel computes exactly what its NumPy reference computes, with the same float32 operation order,
so the graphs are bit-identical; the references stay in the code and the tests compare the two:

- :func:`candidate_rows_kernel` -- regions._candidate_rows(compiled=False) (the grid-cell prefilter's test);
- :func:`crop_kernel` -- regions.crop_regions_reference (gripper-frame box tests of the prefiltered cell
  rows, survivors sorted by (grasp, scene index));
- :func:`fps_groups_kernel` -- sampling.fps_planes (farthest point sampling of every grasp's region
  points, without padding: a vectorised distance update and a block argmax per step);
  :func:`fps_regions_kernel` does both regions after one branch-free split of the crop;
- :func:`assemble_kernel` -- build._assemble (union of the picks, kNN k nearest by (distance, index)
  as k rounds of a vectorised integer-key minimum, written straight into CSR arrays);
- :func:`build_chunk_kernel` -- the three above fused grasp by grasp (what build_graphs runs);
- :func:`knn_dense_kernel` -- sampling.knn_planes on padded batches (the loader's inside-only kNN);
- :func:`densify_kernel` -- csr.densify's row gathers into the padded (B, N, 5) / (B, N, k) batch.

All are serial (``kernel``, GIL released): callers parallelise over chunks in threads, and a serial
kernel's result cannot depend on the thread count. fastmath stays off (no reassociation, no FMA).
"""

from __future__ import annotations

import numpy as np

from gtg_data.jit import kernel


@kernel
def _radix_order(scene, a, n, key_bits, perm, perm2, hist):
    """The order that sorts scene[a:a + n] (non-negative keys below 2**key_bits) ascending: returns the
    scratch array (perm or perm2, each >= n) whose first n entries hold it.

    LSD radix sort, 8 bits a pass (stable; the keys are unique anyway): a few linear passes instead of a
    comparison sort's n log n mispredicted branches.
    """
    for i in range(n):
        perm[i] = i
    shift = 0
    while shift < key_bits:
        hist[:] = 0
        for i in range(n):
            hist[((scene[a + perm[i]] >> shift) & 255) + 1] += 1
        for d in range(256):
            hist[d + 1] += hist[d]
        for i in range(n):
            d = (scene[a + perm[i]] >> shift) & 255
            perm2[hist[d]] = perm[i]
            hist[d] += 1
        perm, perm2 = perm2, perm
        shift += 8
    return perm


@kernel
def _permute_f(arr, a, n, perm, tmp_f):
    """arr[a:a + n] = arr[a + perm[:n]] (float32; tmp_f scratch)."""
    for i in range(n):
        tmp_f[i] = arr[a + perm[i]]
    for i in range(n):
        arr[a + i] = tmp_f[i]


@kernel
def _permute_i(arr, a, n, perm, tmp_i):
    """arr[a:a + n] = arr[a + perm[:n]] (int64; tmp_i scratch)."""
    for i in range(n):
        tmp_i[i] = arr[a + perm[i]]
    for i in range(n):
        arr[a + i] = tmp_i[i]


@kernel
def _sort_segment(qx, qy, qz, scene, ins, a, b, key_bits, perm, perm2, tmp_f, tmp_i, hist):
    """Sort scene[a:b] ascending (_radix_order), permuting qx, qy, qz, ins alike. perm, perm2, tmp_f, tmp_i:
    scratch of >= b - a."""
    n = b - a
    order = _radix_order(scene, a, n, key_bits, perm, perm2, hist)
    _permute_f(qx, a, n, order, tmp_f)
    _permute_f(qy, a, n, order, tmp_f)
    _permute_f(qz, a, n, order, tmp_f)
    _permute_i(scene, a, n, order, tmp_i)
    for i in range(n):
        tmp_i[i] = ins[a + order[i]]
    for i in range(n):
        ins[a + i] = tmp_i[i] != 0


@kernel
def candidate_rows_kernel(group, cell, cell_centres, centre, rot, bound, row_start, row_count):
    """regions._candidate_rows' cell test and row expansion (its NumPy form, same float64 operations).

    group, cell (pairs,) from the ball search (groups ascending); cell_centres (cells, 3), centre (G, 3),
    rot (G, 3, 3), bound (G, 3) float64. Keeps a pair when |(cell centre - centre) . R[:, a]| <= bound[a]
    on all three axes and returns (group, row) of every row of the kept cells: group (rows,), row (rows,).
    """
    npairs = group.shape[0]
    keep = np.empty(npairs, np.bool_)
    total = 0
    for p in range(npairs):
        g = group[p]
        c = cell[p]
        r0 = cell_centres[c, 0] - centre[g, 0]
        r1 = cell_centres[c, 1] - centre[g, 1]
        r2 = cell_centres[c, 2] - centre[g, 2]
        ok = True
        for a in range(3):
            q = r0 * rot[g, 0, a]
            q += r1 * rot[g, 1, a]
            q += r2 * rot[g, 2, a]
            ok &= abs(q) <= bound[g, a]
        keep[p] = ok
        total += row_count[c] if ok else 0
    out_group = np.empty(total, np.int64)
    out_row = np.empty(total, np.int64)
    n = 0
    for p in range(npairs):
        if keep[p]:
            c = cell[p]
            for r in range(row_start[c], row_start[c] + row_count[c]):
                out_group[n] = group[p]
                out_row[n] = r
                n += 1
    return out_group, out_row


@kernel
def crop_kernel(group, row, row_xyz, rot, off, outer_lo, outer_hi, inner_lo, inner_hi, rows_flat, num_groups):
    """Gripper-frame coordinates and inside flags of every scene point of the cell rows that pass the boxes.

    group (pairs,) ascending grasp index, row (pairs,) cell row of each (grasp, row) pair; row_xyz
    (rows, slots, 3) float32 coordinates of each row's points (NaN padding fails every test); rot (G, 3, 3)
    and off (G, 3) float32 (q_a = p . R[:, a] - off[a], in gripper_axis's order); boxes (G, 3) float32
    (strict bounds). rows_flat (rows * slots,) scene index of each slot. Returns planes (3, F) float32,
    group (F,) int64, inside (F,) bool and starts (G + 1,) int64, survivors sorted by (grasp, scene index).
    """
    npairs = group.shape[0]
    slots = row_xyz.shape[1]
    cap = npairs * slots
    qx = np.empty(cap, np.float32)
    qy = np.empty(cap, np.float32)
    qz = np.empty(cap, np.float32)
    scene = np.empty(cap, np.int64)
    ins = np.empty(cap, np.bool_)
    starts = np.zeros(num_groups + 1, np.int64)
    key_bits = 1
    while (np.int64(1) << key_bits) <= rows_flat.shape[0]:
        key_bits += 1
    perm = np.empty(cap, np.int64)
    perm2 = np.empty(cap, np.int64)
    tmp_f = np.empty(cap, np.float32)
    tmp_i = np.empty(cap, np.int64)
    hist = np.empty(257, np.int64)
    n = 0
    p = 0
    while p < npairs:
        g = group[p]
        first = n
        r00 = rot[g, 0, 0]
        r10 = rot[g, 1, 0]
        r20 = rot[g, 2, 0]
        r01 = rot[g, 0, 1]
        r11 = rot[g, 1, 1]
        r21 = rot[g, 2, 1]
        r02 = rot[g, 0, 2]
        r12 = rot[g, 1, 2]
        r22 = rot[g, 2, 2]
        c0 = off[g, 0]
        c1 = off[g, 1]
        c2 = off[g, 2]
        olo0, olo1, olo2 = outer_lo[g, 0], outer_lo[g, 1], outer_lo[g, 2]
        ohi0, ohi1, ohi2 = outer_hi[g, 0], outer_hi[g, 1], outer_hi[g, 2]
        ilo0, ilo1, ilo2 = inner_lo[g, 0], inner_lo[g, 1], inner_lo[g, 2]
        ihi0, ihi1, ihi2 = inner_hi[g, 0], inner_hi[g, 1], inner_hi[g, 2]
        while p < npairs and group[p] == g:
            r = row[p]
            for j in range(slots):  # branch-free: every candidate is written, the count advances if it passes
                x = row_xyz[r, j, 0]
                y = row_xyz[r, j, 1]
                z = row_xyz[r, j, 2]
                q0 = x * r00
                q0 += y * r10
                q0 += z * r20
                q0 -= c0
                q1 = x * r01
                q1 += y * r11
                q1 += z * r21
                q1 -= c1
                q2 = x * r02
                q2 += y * r12
                q2 += z * r22
                q2 -= c2
                ok = (q0 > olo0) & (q0 < ohi0) & (q1 > olo1) & (q1 < ohi1) & (q2 > olo2) & (q2 < ohi2)
                qx[n] = q0
                qy[n] = q1
                qz[n] = q2
                scene[n] = rows_flat[r * slots + j]
                ins[n] = (q0 > ilo0) & (q0 < ihi0) & (q1 > ilo1) & (q1 < ihi1) & (q2 > ilo2) & (q2 < ihi2)
                n += np.int64(ok)
            p += 1
        starts[g + 1] = n - first  # counts for now
        if n - first > 1:  # order the grasp's survivors by scene index (unique within a grasp)
            _sort_segment(qx, qy, qz, scene, ins, first, n, key_bits, perm, perm2, tmp_f, tmp_i, hist)
    for g in range(num_groups):
        starts[g + 1] += starts[g]
    planes = np.empty((3, n), np.float32)
    planes[0] = qx[:n]
    planes[1] = qy[:n]
    planes[2] = qz[:n]
    grp = np.empty(n, np.int64)
    for g in range(num_groups):
        grp[starts[g]:starts[g + 1]] = g
    return planes, grp, ins[:n].copy(), starts


@kernel
def _fps_update(bx, by, bz, mind, n, px, py, pz):
    """mind = minimum(mind, squared distance to (px, py, pz)) over n points, _plane_sq_dist's float32 order.

    No reduction in the loop, so LLVM vectorises it (the argmax is a separate pass: _first_max).
    """
    for i in range(n):
        d = bx[i] - px
        d = d * d
        t = by[i] - py
        d = d + t * t
        t = bz[i] - pz
        d = d + t * t
        v = mind[i]
        mind[i] = d if d < v else v


_BLOCK = 64  # elements per block of _first_max's block maxima


@kernel
def _first_max(bits, n, block_max):
    """Index of the first maximum of bits[:n] (int32), as np.argmax: block maxima (vectorised integer max),
    then a scan of the first block holding the maximum. block_max: scratch of ceil(n / 64) int32.

    Called on the int32 view of FPS's min-distance array: its values are +0 .. +inf or -1.0, and for those
    the signed int32 order of the bit patterns is the float order (equal floats have equal bits).
    """
    nb = (n + _BLOCK - 1) // _BLOCK
    top = np.int32(-2147483648)
    for b in range(nb):
        m = np.int32(-2147483648)
        for i in range(b * _BLOCK, min(n, (b + 1) * _BLOCK)):
            v = bits[i]
            m = v if v > m else m
        block_max[b] = m
        top = m if m > top else top
    b = 0
    while block_max[b] != top:
        b += 1
    i = b * _BLOCK
    while bits[i] != top:
        i += 1
    return i


@kernel
def _fps_run(bx, by, bz, flat, n, m, out, g, mind, block_max):
    """FPS of the n > 0 points bx, by, bz (one region of grasp g, in flat order) into out[g, :min(m, n)].

    Start: the point nearest the centroid (float64 sum in flat order, then float32; first index on ties);
    then the point farthest from the picks (first index on ties), each point at most once -- fps_planes'
    rules. mind (>= n,) float32 and block_max scratch.
    """
    inf = np.float32(np.inf)
    bits = mind.view(np.int32)
    sx = 0.0
    sy = 0.0
    sz = 0.0
    for i in range(n):
        sx += np.float64(bx[i])
        sy += np.float64(by[i])
        sz += np.float64(bz[i])
    cx = np.float32(sx / n)
    cy = np.float32(sy / n)
    cz = np.float32(sz / n)
    cur = 0
    best = inf
    for i in range(n):
        d = bx[i] - cx
        d = d * d
        t = by[i] - cy
        d = d + t * t
        t = bz[i] - cz
        d = d + t * t
        if d < best:
            best = d
            cur = i
        mind[i] = inf
    steps = min(m, n)
    for s in range(steps):
        out[g, s] = flat[cur]
        if s == steps - 1:
            break
        mind[cur] = np.float32(-1.0)  # never picked twice (its distance 0 keeps the -1)
        _fps_update(bx, by, bz, mind, n, bx[cur], by[cur], bz[cur])
        cur = _first_max(bits, n, block_max)  # first index of the farthest point, as argmax


@kernel
def fps_groups_kernel(planes, starts, inside, want_inside, m, out):
    """Farthest point sampling of up to m points of one region of every grasp, into out (G, m) (-1 unused).

    planes (3, F) float32 sorted by grasp, starts (G + 1,) each grasp's run, inside (F,) bool; the region is
    the inside points (want_inside) or the others. Picks are flat indices into planes (rules: _fps_run).
    """
    g_count = starts.shape[0] - 1
    out[:] = -1
    if m == 0:
        return out
    cap = 0
    for g in range(g_count):
        cap = max(cap, starts[g + 1] - starts[g])
    bx = np.empty(cap, np.float32)
    by = np.empty(cap, np.float32)
    bz = np.empty(cap, np.float32)
    flat = np.empty(cap, np.int64)
    mind = np.empty(cap, np.float32)
    block_max = np.empty((cap + _BLOCK - 1) // _BLOCK + 1, np.int32)
    for g in range(g_count):
        n = 0
        for i in range(starts[g], starts[g + 1]):
            if inside[i] == want_inside:
                bx[n] = planes[0, i]
                by[n] = planes[1, i]
                bz[n] = planes[2, i]
                flat[n] = i
                n += 1
        if n > 0:
            _fps_run(bx, by, bz, flat, n, m, out, g, mind, block_max)
    return out


@kernel
def fps_regions_kernel(planes, starts, inside, m_in, m_out, out_in, out_out):
    """fps_groups_kernel of both regions in one pass over the crop: out_in (G, m_in), out_out (G, m_out).

    Each grasp's run is split into its inside and outside points branch-free (every point is written to
    both buffers, each count advances by its flag), then each region is sampled (_fps_run).
    """
    g_count = starts.shape[0] - 1
    out_in[:] = -1
    out_out[:] = -1
    cap = 1
    for g in range(g_count):
        cap = max(cap, starts[g + 1] - starts[g])
    ix = np.empty(cap, np.float32)
    iy = np.empty(cap, np.float32)
    iz = np.empty(cap, np.float32)
    iflat = np.empty(cap, np.int64)
    ox = np.empty(cap, np.float32)
    oy = np.empty(cap, np.float32)
    oz = np.empty(cap, np.float32)
    oflat = np.empty(cap, np.int64)
    mind = np.empty(cap, np.float32)
    block_max = np.empty((cap + _BLOCK - 1) // _BLOCK + 1, np.int32)
    for g in range(g_count):
        ni = 0
        no = 0
        for i in range(starts[g], starts[g + 1]):
            x = planes[0, i]
            y = planes[1, i]
            z = planes[2, i]
            ix[ni] = x
            iy[ni] = y
            iz[ni] = z
            iflat[ni] = i
            ox[no] = x
            oy[no] = y
            oz[no] = z
            oflat[no] = i
            f = np.int64(inside[i])
            ni += f
            no += 1 - f
        if ni > 0 and m_in > 0:
            _fps_run(ix, iy, iz, iflat, ni, m_in, out_in, g, mind, block_max)
        if no > 0 and m_out > 0:
            _fps_run(ox, oy, oz, oflat, no, m_out, out_out, g, mind, block_max)
    return out_in, out_out


@kernel
def _sq_dist_row(x, y, z, n, px, py, pz, row):
    """row[j] = squared distance of node j to (px, py, pz), pair_sq_dist's float32 order ((a-b)^2 is symmetric)."""
    for j in range(n):
        d = px - x[j]
        d = d * d
        t = py - y[j]
        d = d + t * t
        t = pz - z[j]
        d = d + t * t
        row[j] = d


@kernel
def _knn_rows(x, y, z, n, k, dist, row, nbr, base):
    """k nearest of every node among n nodes (coordinates x, y, z), into nbr[base + i] (uint8); builder rules.

    Neighbours by (squared distance, index), no self; fewer than k others: the nearest repeats; a lone node
    points to itself. dist (k,) and row (n,) float32 scratch.
    """
    if n == 1:
        for j in range(k):
            nbr[base, j] = 0
        return
    real = min(k, n - 1)
    last = real - 1
    for i in range(n):
        _sq_dist_row(x, y, z, n, x[i], y[i], z[i], row)
        # the first `real` others, insertion-sorted (strict <: equal distances keep the lower index first)
        cnt = 0
        j = 0
        while cnt < real:
            if j != i:
                d = row[j]
                pos = cnt
                while pos > 0 and d < dist[pos - 1]:
                    dist[pos] = dist[pos - 1]
                    nbr[base + i, pos] = nbr[base + i, pos - 1]
                    pos -= 1
                dist[pos] = d
                nbr[base + i, pos] = j
                cnt += 1
            j += 1
        row[i] = np.float32(np.inf)  # never beats the kept k-th (strict <), so no self loop
        thr = dist[last]
        for jj in range(j, n):
            d = row[jj]
            if d < thr:  # rare once the list holds near points: a predictable branch
                pos = last
                while pos > 0 and d < dist[pos - 1]:
                    dist[pos] = dist[pos - 1]
                    nbr[base + i, pos] = nbr[base + i, pos - 1]
                    pos -= 1
                dist[pos] = d
                nbr[base + i, pos] = jj
                thr = dist[last]
        for jj in range(real, k):
            nbr[base + i, jj] = nbr[base + i, 0]


_KEY_SHIFT = 16  # low bits of a kNN key hold the node index (graphs have at most 256 nodes)
_KEY_NONE = np.int64(0x7FFFFFFFFFFFFFFF)  # a key that never wins (self, and neighbours already taken)


@kernel
def _knn_keys(x, y, z, n, k, keys, nbr, base):
    """_knn_rows' result (the k nearest by (squared distance, index), no self) through integer keys.

    Each other node j gets the key (bits of its float32 squared distance) << 16 | j: distances are >= +0,
    whose int32 bit patterns order as the floats do, so the key order is the (distance, index) order, and
    the k nearest are k rounds of an integer minimum, which vectorises (a float argmin does not), with no
    data-dependent branch. The first round is fused with the distance pass. keys: (n,) int64 scratch.
    """
    if n == 1:
        for j in range(k):
            nbr[base, j] = 0
        return
    real = min(k, n - 1)
    for i in range(n):
        xi = x[i]
        yi = y[i]
        zi = z[i]
        low = _KEY_NONE
        for j in range(n):
            t = xi - x[j]
            d = t * t
            t = yi - y[j]
            d = d + t * t
            t = zi - z[j]
            d = d + t * t
            key = (np.int64(np.float32(d).view(np.int32)) << _KEY_SHIFT) | j
            key = _KEY_NONE if j == i else key
            keys[j] = key
            low = key if key < low else low
        for s in range(real):
            if s > 0:
                low = _KEY_NONE
                for j in range(n):
                    v = keys[j]
                    low = v if v < low else low
            j = low & ((1 << _KEY_SHIFT) - 1)
            nbr[base + i, s] = j
            keys[j] = _KEY_NONE
        for s in range(real, k):  # fewer than k others: the nearest repeats
            nbr[base + i, s] = nbr[base + i, 0]


@kernel
def assemble_kernel(planes, sel_in, sel_out, k):
    """CSR arrays of the graphs: inside picks then outside picks of each grasp, kNN over their union.

    planes (3, F) float32, sel_in (G, mi) / sel_out (G, mo) left-aligned flat picks (-1 unused). Returns
    node_xyz (M, 3) float32, node_region (M,) uint8, nbr (M, k) uint8, node_ptr (G + 1,) int64, n_inside (G,).
    """
    g_count = sel_in.shape[0]
    mi = sel_in.shape[1]
    mo = sel_out.shape[1]
    n_in = np.zeros(g_count, np.int64)
    ptr = np.zeros(g_count + 1, np.int64)
    for g in range(g_count):
        a = 0
        while a < mi and sel_in[g, a] >= 0:
            a += 1
        b = 0
        while b < mo and sel_out[g, b] >= 0:
            b += 1
        n_in[g] = a
        ptr[g + 1] = ptr[g] + a + b
    total = ptr[g_count]
    xyz = np.empty((total, 3), np.float32)
    region = np.empty(total, np.uint8)
    nbr = np.empty((total, k), np.uint8)
    width = mi + mo
    x = np.empty(width, np.float32)
    y = np.empty(width, np.float32)
    z = np.empty(width, np.float32)
    keys = np.empty(width, np.int64)
    for g in range(g_count):
        base = ptr[g]
        n = ptr[g + 1] - base
        for a in range(n):
            src = sel_in[g, a] if a < n_in[g] else sel_out[g, a - n_in[g]]
            x[a] = planes[0, src]
            y[a] = planes[1, src]
            z[a] = planes[2, src]
            xyz[base + a, 0] = x[a]
            xyz[base + a, 1] = y[a]
            xyz[base + a, 2] = z[a]
            region[base + a] = 0 if a < n_in[g] else 1
        if n > 0:
            _knn_keys(x, y, z, n, k, keys, nbr, base)
    return xyz, region, nbr, ptr, n_in


@kernel
def build_chunk_kernel(group, row, row_xyz, rot, off, outer_lo, outer_hi, inner_lo, inner_hi, rows_flat,
                       num_groups, m_in, m_out, k):
    """The graphs of a chunk of grasps in one pass, grasp by grasp: crop_kernel + fps_regions_kernel +
    assemble_kernel fused, with the same float32 operations in the same order (bit-identical graphs).

    Inputs as crop_kernel's. Each grasp's cropped points go straight into two small region buffers (inside,
    outside; branch-free), each sorted by scene index (the order crop_kernel gives a region), sampled by FPS
    (_fps_run) and joined into the graph's nodes, whose kNN (_knn_keys) is written into the CSR arrays: no
    chunk-sized intermediate arrays (their first-touch page faults cost as much as the box tests), and
    every grasp's points stay in cache from the crop to the kNN. Returns assemble_kernel's arrays.
    """
    npairs = group.shape[0]
    slots = row_xyz.shape[1]
    cap = 1  # most candidate points of one grasp
    p = 0
    while p < npairs:
        q = p
        while q < npairs and group[q] == group[p]:
            q += 1
        cap = max(cap, (q - p) * slots)
        p = q
    ix = np.empty(cap, np.float32)
    iy = np.empty(cap, np.float32)
    iz = np.empty(cap, np.float32)
    isc = np.empty(cap, np.int64)
    ox = np.empty(cap, np.float32)
    oy = np.empty(cap, np.float32)
    oz = np.empty(cap, np.float32)
    osc = np.empty(cap, np.int64)
    ident = np.arange(cap)
    key_bits = 1
    while (np.int64(1) << key_bits) <= rows_flat.shape[0]:
        key_bits += 1
    perm = np.empty(cap, np.int64)
    perm2 = np.empty(cap, np.int64)
    tmp_f = np.empty(cap, np.float32)
    hist = np.empty(257, np.int64)
    mind = np.empty(cap, np.float32)
    block_max = np.empty((cap + _BLOCK - 1) // _BLOCK + 1, np.int32)
    width = m_in + m_out
    xyz = np.empty((num_groups * width, 3), np.float32)
    region = np.empty(num_groups * width, np.uint8)
    nbr = np.empty((num_groups * width, k), np.uint8)
    ptr = np.zeros(num_groups + 1, np.int64)
    n_in = np.zeros(num_groups, np.int64)
    pick_in = np.empty((1, max(m_in, 1)), np.int64)
    pick_out = np.empty((1, max(m_out, 1)), np.int64)
    x = np.empty(max(width, 1), np.float32)
    y = np.empty(max(width, 1), np.float32)
    z = np.empty(max(width, 1), np.float32)
    keys = np.empty(max(width, 1), np.int64)
    p = 0
    for g in range(num_groups):
        ni = 0
        no = 0
        if p < npairs and group[p] == g:
            r00 = rot[g, 0, 0]
            r10 = rot[g, 1, 0]
            r20 = rot[g, 2, 0]
            r01 = rot[g, 0, 1]
            r11 = rot[g, 1, 1]
            r21 = rot[g, 2, 1]
            r02 = rot[g, 0, 2]
            r12 = rot[g, 1, 2]
            r22 = rot[g, 2, 2]
            c0 = off[g, 0]
            c1 = off[g, 1]
            c2 = off[g, 2]
            olo0, olo1, olo2 = outer_lo[g, 0], outer_lo[g, 1], outer_lo[g, 2]
            ohi0, ohi1, ohi2 = outer_hi[g, 0], outer_hi[g, 1], outer_hi[g, 2]
            ilo0, ilo1, ilo2 = inner_lo[g, 0], inner_lo[g, 1], inner_lo[g, 2]
            ihi0, ihi1, ihi2 = inner_hi[g, 0], inner_hi[g, 1], inner_hi[g, 2]
            while p < npairs and group[p] == g:
                r = row[p]
                for j in range(slots):  # crop_kernel's arithmetic; each point is written to both buffers
                    px = row_xyz[r, j, 0]
                    py = row_xyz[r, j, 1]
                    pz = row_xyz[r, j, 2]
                    q0 = px * r00
                    q0 += py * r10
                    q0 += pz * r20
                    q0 -= c0
                    q1 = px * r01
                    q1 += py * r11
                    q1 += pz * r21
                    q1 -= c1
                    q2 = px * r02
                    q2 += py * r12
                    q2 += pz * r22
                    q2 -= c2
                    ok = (q0 > olo0) & (q0 < ohi0) & (q1 > olo1) & (q1 < ohi1) & (q2 > olo2) & (q2 < ohi2)
                    inn = (q0 > ilo0) & (q0 < ihi0) & (q1 > ilo1) & (q1 < ihi1) & (q2 > ilo2) & (q2 < ihi2)
                    sc = rows_flat[r * slots + j]
                    ix[ni] = q0
                    iy[ni] = q1
                    iz[ni] = q2
                    isc[ni] = sc
                    ox[no] = q0
                    oy[no] = q1
                    oz[no] = q2
                    osc[no] = sc
                    both = np.int64(ok & inn)
                    ni += both
                    no += np.int64(ok) - both
                p += 1
        for bx, by, bz, bs, nr in ((ix, iy, iz, isc, ni), (ox, oy, oz, osc, no)):
            if nr > 1:  # a region's points in scene-index order, as crop_kernel leaves them
                order = _radix_order(bs, 0, nr, key_bits, perm, perm2, hist)
                _permute_f(bx, 0, nr, order, tmp_f)
                _permute_f(by, 0, nr, order, tmp_f)
                _permute_f(bz, 0, nr, order, tmp_f)
        a_cnt = min(m_in, ni)
        b_cnt = min(m_out, no)
        if a_cnt > 0:
            _fps_run(ix, iy, iz, ident, ni, m_in, pick_in, 0, mind, block_max)
        if b_cnt > 0:
            _fps_run(ox, oy, oz, ident, no, m_out, pick_out, 0, mind, block_max)
        base = ptr[g]
        for s in range(a_cnt):
            c = pick_in[0, s]
            x[s] = ix[c]
            y[s] = iy[c]
            z[s] = iz[c]
            region[base + s] = 0
        for s in range(b_cnt):
            c = pick_out[0, s]
            x[a_cnt + s] = ox[c]
            y[a_cnt + s] = oy[c]
            z[a_cnt + s] = oz[c]
            region[base + a_cnt + s] = 1
        n = a_cnt + b_cnt
        for s in range(n):
            xyz[base + s, 0] = x[s]
            xyz[base + s, 1] = y[s]
            xyz[base + s, 2] = z[s]
        if n > 0:
            _knn_keys(x, y, z, n, k, keys, nbr, base)
        ptr[g + 1] = base + n
        n_in[g] = a_cnt
    total = ptr[num_groups]
    return xyz[:total], region[:total], nbr[:total], ptr, n_in


@kernel
def knn_dense_kernel(xyz, num_nodes, k):
    """knn_padded's result for a padded batch xyz (B, n, 3) float32 with num_nodes real slots: (B, n, k) int64."""
    b = xyz.shape[0]
    n = xyz.shape[1]
    out = np.empty((b, n, k), np.int64)
    x = np.empty(n, np.float32)
    y = np.empty(n, np.float32)
    z = np.empty(n, np.float32)
    dist = np.empty(max(k, 1), np.float32)
    x_row = np.empty(n, np.float32)
    for g in range(b):
        c = num_nodes[g]
        for i in range(c):
            x[i] = xyz[g, i, 0]
            y[i] = xyz[g, i, 1]
            z[i] = xyz[g, i, 2]
        if c > 0:
            _knn_rows(x, y, z, c, k, dist, x_row, out[g], 0)
        for i in range(c, n):
            for j in range(k):
                out[g, i, j] = i
    return out


@kernel
def densify_kernel(xyz, region, nbr, first, counts, max_nodes, k, x, nb, mask):
    """Fill the padded batch x (B, N, 5) float32, nb (B, N, k) int64, mask (B, N) bool from CSR rows.

    Graph g's real nodes are rows first[g] .. first[g] + counts[g] - 1 of xyz (M, 3), region (M,) and nbr
    (M, k'); features are (x, y, z, inside, outside); padding slots get zero features, mask False and
    neighbours pointing to themselves. nbr may be None-like (shape (0, k)): then nb is left to the caller.
    """
    b = first.shape[0]
    fill_nbr = nbr.shape[0] > 0
    for g in range(b):
        c = counts[g]
        f = first[g]
        for s in range(max_nodes):
            if s < c:
                r = f + s
                x[g, s, 0] = xyz[r, 0]
                x[g, s, 1] = xyz[r, 1]
                x[g, s, 2] = xyz[r, 2]
                inside = region[r] == 0
                x[g, s, 3] = np.float32(1.0) if inside else np.float32(0.0)
                x[g, s, 4] = np.float32(0.0) if inside else np.float32(1.0)
                mask[g, s] = True
                if fill_nbr:
                    for j in range(k):
                        nb[g, s, j] = nbr[r, j]
            else:
                for j in range(5):
                    x[g, s, j] = np.float32(0.0)
                mask[g, s] = False
                if fill_nbr:
                    for j in range(k):
                        nb[g, s, j] = s
