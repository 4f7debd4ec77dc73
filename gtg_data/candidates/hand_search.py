"""GPG's finger-placement search as one compiled pass per sample (gpg.md §5-§6), parallel over samples.

Each sample crops its neighbourhood (the points within R_hand with |q_z| < hand_height, found through the
cells of :class:`~gtg_data.candidates._hood.CellGrid` with conservative float64 box tests) and then runs,
for every orientation, the tests of the numpy search (:func:`gtg_data.candidates.gpg._search_chunk`, the
reference the tests compare with): nothing behind the base and a non-empty closing region at the first
fingertip position, the finger occupancy of the 2n finger positions, the middle free placement, the
deepening in 5 mm steps, the closing region and the antipodal labelling. Every coordinate is computed with
the same float64 operations in the same order as the reference, so the results are identical, not close.
"""

from __future__ import annotations

import numpy as np

from gtg_data.jit import parallel_kernel, prange

RESULT_KEYS = ("valid", "idx", "top", "center", "surface", "gpg_width_raw", "object_width", "half", "full")


def search_hands(grid, samples, normal, binormal, axis, n_all, config) -> dict:
    """Hand search of `samples` (cloud indices) with their Darboux frames; a dict of (K, S) arrays.

    Same inputs and outputs as :func:`gtg_data.candidates.gpg._search_chunk` (any number of samples).
    """
    S = len(samples)
    angles = np.asarray(config.angles, np.float64)
    n_pl = int(config.num_finger_placements)
    offs = np.asarray(config.finger_offsets(), np.float64)
    fw = float(config.finger_width)
    step = (offs[n_pl - 1] - offs[0]) / (n_pl - 1) if n_pl > 1 else np.inf
    fast_fingers = bool(step - fw > 1e-6 * step and offs[n_pl - 1] == offs[n_pl])
    pos = np.concatenate([offs[:n_pl], offs[n_pl + 1:]]) if fast_fingers else offs
    radius = float(config.hand_radius)
    out = _search_kernel(
        grid.points, grid.normals, grid.start, grid.count, grid.box_c64, grid.box_h64, float(grid.margin),
        np.ascontiguousarray(grid.inverse[np.asarray(samples, np.int64)]),
        np.ascontiguousarray(normal, np.float64), np.ascontiguousarray(binormal, np.float64),
        np.ascontiguousarray(axis, np.float64), np.asarray(n_all, np.int64).reshape(S),
        np.cos(angles), np.sin(angles), offs, pos, fast_fingers, float(step), n_pl, fw,
        float(config.hand_depth), float(config.hand_height), radius, radius * radius,
        np.asarray(config.deepen_tops(), np.float64), float(np.cos(np.deg2rad(config.friction_cone_deg))),
        float(config.extremal_thresh), int(config.min_viable), bool(config.quirk_surface_lateral),
        bool(config.quirk_duplicate_first_neighbor))
    return dict(zip(RESULT_KEYS, out))


@parallel_kernel
def _search_kernel(pts, nrm, cell_start, cell_count, box_c, box_h, margin, sample_pos, normal, binormal, axis,
                   n_all, cos_t, sin_t, offs, fpos, fast_fingers, step, n_pl, fw, hd, hh, radius, r2, tops,
                   cos_fc, ext, min_viable, quirk_surface, quirk_dup):
    K = cos_t.shape[0]
    S = sample_pos.shape[0]
    n_cells = cell_start.shape[0]
    n_tops = tops.shape[0]
    top0 = tops[0]
    npos = fpos.shape[0]
    valid = np.zeros((K, S), np.bool_)
    idx_out = np.zeros((K, S), np.int64)
    top_out = np.zeros((K, S))
    center = np.zeros((K, S))
    surface = np.zeros((K, S))
    width_raw = np.zeros((K, S))
    obj_width = np.zeros((K, S))
    half_out = np.zeros((K, S), np.bool_)
    full_out = np.zeros((K, S), np.bool_)
    for s in prange(S):
        sp = sample_pos[s]
        cx, cy, cz = pts[sp, 0], pts[sp, 1], pts[sp, 2]
        n0, n1, n2 = normal[s, 0], normal[s, 1], normal[s, 2]
        b0, b1, b2 = binormal[s, 0], binormal[s, 1], binormal[s, 2]
        a0, a1, a2 = axis[s, 0], axis[s, 1], axis[s, 2]
        aa0, aa1, aa2 = abs(a0), abs(a1), abs(a2)
        # Stage 0: cells that may reach the sphere and the slab (conservative), then the exact crop tests.
        keep_cells = np.empty(n_cells, np.int64)
        nk = 0
        total = 0
        for c in range(n_cells):
            ex = box_c[c, 0] - cx
            ey = box_c[c, 1] - cy
            ez = box_c[c, 2] - cz
            hx, hy, hz = box_h[c, 0], box_h[c, 1], box_h[c, 2]
            reach = radius + np.sqrt(hx * hx + hy * hy + hz * hz) + margin
            if ex * ex + ey * ey + ez * ez > reach * reach:
                continue
            if abs(ex * a0 + ey * a1 + ez * a2) > hh + hx * aa0 + hy * aa1 + hz * aa2 + margin:
                continue
            keep_cells[nk] = c
            nk += 1
            total += cell_count[c]
        dn = np.empty(total)
        db = np.empty(total)
        qz = np.empty(total)
        nn = np.empty(total)
        nb = np.empty(total)
        own = np.empty(total, np.bool_)
        m = 0
        for u in range(nk):
            c = keep_cells[u]
            for p in range(cell_start[c], cell_start[c] + cell_count[c]):
                dx = pts[p, 0] - cx
                dy = pts[p, 1] - cy
                dz = pts[p, 2] - cz
                qa = dx * a0
                qa += dy * a1
                qa += dz * a2
                if not abs(qa) < hh:
                    continue
                if not (dx * dx + dy * dy) + dz * dz <= r2:
                    continue
                dn[m] = dx * n0 + dy * n1 + dz * n2
                db[m] = dx * b0 + dy * b1 + dz * b2
                qz[m] = -qa
                pn0, pn1, pn2 = nrm[p, 0], nrm[p, 1], nrm[p, 2]
                nn[m] = pn0 * n0 + pn1 * n1 + pn2 * n2
                nb[m] = pn0 * b0 + pn1 * b1 + pn2 * b2
                own[m] = p == sp
                m += 1
        if m == 0:
            continue
        qx = np.empty(m)
        qy = np.empty(m)
        fm = np.empty(m, np.int64)  # finger position of each point (fast finger test), -1 if none
        occ = np.empty(2 * n_pl, np.bool_)
        for k in range(K):
            ck, sk = cos_t[k], sin_t[k]
            nck = -ck
            minx = np.inf
            for t in range(m):
                v = nck * dn[t] + sk * db[t]
                qx[t] = v
                if v < minx:
                    minx = v
            # first evaluateFingers test at top0: nothing behind the base, C non-empty
            if not (minx >= top0 - hd and minx < top0):
                continue
            for j in range(2 * n_pl):
                occ[j] = False
            for t in range(m):
                if qx[t] < hd:
                    y = dn[t] * sk
                    y += ck * db[t]
                    qy[t] = y
                    if fast_fingers:
                        mm = np.int64(np.floor((y - fpos[0]) * (1.0 / step) + 1e-9))
                        if mm < 0:
                            mm = 0
                        if mm > npos - 1:
                            mm = npos - 1
                        s_m = fpos[mm]
                        if not (y > s_m and y < s_m + fw):
                            mm = -1
                        fm[t] = mm
                        if mm >= 0 and qx[t] < top0:
                            if mm < n_pl:
                                occ[mm] = True
                            if mm >= n_pl - 1:
                                occ[mm + 1] = True
                    elif qx[t] < top0:
                        for j in range(2 * n_pl):
                            if y > offs[j] and y < offs[j] + fw:
                                occ[j] = True
            count = 0
            for i in range(n_pl):
                if not occ[i] and not occ[n_pl + i]:
                    count += 1
            if count == 0:
                continue
            rank = (count + 1) // 2  # ceil(count / 2): the middle free placement
            idx = 0
            seen = 0
            for i in range(n_pl):
                if not occ[i] and not occ[n_pl + i]:
                    seen += 1
                    if seen == rank:
                        idx = i
                        break
            # deepenHand: the deepest top with nothing behind the base and no finger point in front of it
            sl, sr = offs[idx], offs[n_pl + idx]
            min_fx = np.inf
            for t in range(m):
                if qx[t] < hd:
                    if fast_fingers:
                        inside = fm[t] == idx or fm[t] == idx + (n_pl - 1)
                    else:
                        y = qy[t]
                        inside = (y > sl and y < sl + fw) or (y > sr and y < sr + fw)
                    if inside and qx[t] < min_fx:
                        min_fx = qx[t]
            steps = 0
            for u in range(1, n_tops):
                if minx >= tops[u] - hd and min_fx >= tops[u]:
                    steps += 1
                else:
                    break
            top = tops[steps]
            bottom = top - hd
            left = offs[idx] + fw
            right = offs[n_pl + idx]
            # closing region: extents, then the antipodal labelling
            n_close = 0
            min_cx = np.inf
            max_cx = -np.inf
            min_cy = np.inf
            max_cy = -np.inf
            for t in range(m):
                x = qx[t]
                if x < hd and x > bottom and x < top:
                    y = qy[t]
                    if y > left and y < right:
                        n_close += 1
                        min_cx = min(min_cx, x)
                        max_cx = max(max_cx, x)
                        min_cy = min(min_cy, y)
                        max_cy = max(max_cy, y)
            if n_close == 0:
                continue
            lo_y = min_cy + ext
            hi_y = max_cy - ext
            any_l = False
            any_r = False
            lx_hi = -np.inf
            lx_lo = np.inf
            lz_hi = -np.inf
            lz_lo = np.inf
            rx_hi = -np.inf
            rx_lo = np.inf
            rz_hi = -np.inf
            rz_lo = np.inf
            for t in range(m):
                x = qx[t]
                if x < hd and x > bottom and x < top:
                    y = qy[t]
                    if y > left and y < right:
                        ny = sk * nn[t] + ck * nb[t]
                        z = qz[t]
                        if -ny > cos_fc and y < lo_y:
                            any_l = True
                            lx_hi = max(lx_hi, x)
                            lx_lo = min(lx_lo, x)
                            lz_hi = max(lz_hi, z)
                            lz_lo = min(lz_lo, z)
                        if ny > cos_fc and y > hi_y:
                            any_r = True
                            rx_hi = max(rx_hi, x)
                            rx_lo = min(rx_lo, x)
                            rz_hi = max(rz_hi, z)
                            rz_lo = min(rz_lo, z)
            full = False
            if any_l and any_r:
                x_hi = min(lx_hi, rx_hi)
                x_lo = max(lx_lo, rx_lo)
                z_hi = min(lz_hi, rz_hi)
                z_lo = max(lz_lo, rz_lo)
                n_l = 0
                n_r = 0
                for t in range(m):
                    x = qx[t]
                    if x < hd and x > bottom and x < top:
                        y = qy[t]
                        if y > left and y < right:
                            z = qz[t]
                            if x >= x_lo and x <= x_hi and z >= z_lo and z <= z_hi:
                                ny = sk * nn[t] + ck * nb[t]
                                w = 1
                                if quirk_dup and own[t]:
                                    w += n_all[s] - m
                                if -ny > cos_fc and y < lo_y:
                                    n_l += w
                                if ny > cos_fc and y > hi_y:
                                    n_r += w
                full = n_l >= min_viable and n_r >= min_viable
            if quirk_surface:
                surf = np.inf
                for t in range(m):
                    y = dn[t] * sk
                    y += ck * db[t]
                    surf = min(surf, y)
            else:
                surf = min_cx
            valid[k, s] = True
            idx_out[k, s] = idx
            top_out[k, s] = top
            center[k, s] = (left + right) / 2
            surface[k, s] = surf
            width_raw[k, s] = max_cx - min_cx
            obj_width[k, s] = max_cy - min_cy
            half_out[k, s] = any_l or any_r
            full_out[k, s] = full
    return valid, idx_out, top_out, center, surface, width_raw, obj_width, half_out, full_out
