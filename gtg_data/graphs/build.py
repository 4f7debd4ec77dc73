"""Candidate graphs (paper subsec:m2): gripper-frame crop -> inside/outside -> FPS 70+70 -> kNN 5 -> CSRGraphs.

build_graphs is the batched implementation used by the pipeline: its crop, FPS and kNN are compiled
kernels (graphs/kernels.py). build_graphs(..., compiled=False) runs the same batched algorithm in NumPy
(the kernels' reference), and build_graph_single is the plain per-candidate reference both are tested (and
benchmarked) against; all three give bit-identical graphs.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np

from gtg_data.graphs.config import GraphConfig
from gtg_data.graphs.csr import REGION_INSIDE, REGION_OUTSIDE, CSRGraphs
from gtg_data.graphs.regions import (
    PointIndex,
    _crop_setup,
    classify_points,
    crop_regions,
    crop_regions_reference,
    region_boxes,
    to_gripper_frame,
)
from gtg_data.graphs.sampling import fps_planes, knn_planes, pad_planes, sq_dist, take_planes
from gtg_data.grasp import GraspArray


def _check_inputs(points, grasps) -> tuple[np.ndarray, GraspArray]:
    pts = np.asarray(points)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"build_graphs: points must have shape (P, 3), got {pts.shape}")
    pts = pts[np.isfinite(pts).all(axis=1)].astype(np.float32)  # depth holes may arrive as NaN: dropped
    if not isinstance(grasps, GraspArray):
        grasps = GraspArray(np.asarray(grasps))
    ok = grasps.validate()
    if not ok.all():
        bad = np.flatnonzero(~ok)
        raise ValueError(
            f"build_graphs: {len(bad)} grasp row(s) are not finite or have no proper rotation (first: row {bad[0]})"
        )
    return pts, grasps


def _fps_region(planes: np.ndarray, group: np.ndarray, num_groups: int, m: int, config: GraphConfig) -> np.ndarray:
    """FPS of up to m points per grasp of one region; returns (G, m) flat row indices into planes, -1 unused.

    planes (3, F) are the region's gripper-frame coordinates sorted by grasp. Grasps are sorted by
    point count and processed in sub-batches, so padding stays small and the padded batch stays
    within config.max_batch_points (cache-sized buffers).
    """
    out = np.full((num_groups, m), -1, np.int64)
    if m == 0 or planes.shape[1] == 0:
        return out
    counts = np.bincount(group, minlength=num_groups).astype(np.int64)
    starts = np.cumsum(counts) - counts
    order = np.argsort(counts, kind="stable")
    order = order[counts[order] > 0]
    pos = 0
    while pos < len(order):  # one iteration per sub-batch of grasps, not per grasp
        width = int(counts[order[min(pos + config.batch_size, len(order)) - 1]])
        size = max(1, min(config.batch_size, config.max_batch_points // max(width, 1)))
        batch = order[pos:pos + size]
        width = int(counts[batch[-1]])
        xyz, valid, flat = pad_planes(planes, batch, counts, starts, width=width)
        sel, keep = fps_planes(xyz, valid, m)
        picked = np.take_along_axis(flat, np.minimum(sel, width - 1), axis=1)
        out[batch] = np.where(keep, picked, -1)
        pos += size
    return out


def _assemble(planes: np.ndarray, sel_in: np.ndarray, sel_out: np.ndarray, k: int, batch_size: int) -> CSRGraphs:
    """Union (inside first, then outside) of the FPS picks of each grasp, kNN over it, flattened to CSR."""
    g, mi = sel_in.shape
    mo = sel_out.shape[1]
    n_in = (sel_in >= 0).sum(1)
    n_out = (sel_out >= 0).sum(1)
    width = mi + mo
    # union slot of every pick: inside s -> s, outside s -> n_in + s (picks are left-aligned)
    slot_idx = np.concatenate([np.broadcast_to(np.arange(mi), (g, mi)), n_in[:, None] + np.arange(mo)[None, :]], 1)
    picks = np.concatenate([sel_in, sel_out], axis=1)
    used = picks >= 0
    rows = np.broadcast_to(np.arange(g)[:, None], picks.shape)
    union_idx = np.zeros((g, width), np.int64)
    union_idx[rows[used], slot_idx[used]] = picks[used]
    union = take_planes(planes, union_idx)  # (3, g, width); padding slots are overwritten by the kNN
    num = n_in + n_out
    slot = np.arange(width)[None, :]
    valid = slot < num[:, None]
    node_xyz = union[:, valid].T
    node_region = np.where(slot < n_in[:, None], REGION_INSIDE, REGION_OUTSIDE).astype(np.uint8)[valid]
    nbr = np.zeros((g, width, k), np.int64)
    for a in range(0, g, batch_size):  # one padded kNN per batch of graphs
        b = min(a + batch_size, g)
        nbr[a:b] = knn_planes(union[:, a:b], num[a:b], k)
    ptr = np.zeros(g + 1, np.int64)
    np.cumsum(num, out=ptr[1:])
    return CSRGraphs(node_xyz=node_xyz, node_region=node_region, nbr=nbr[valid].astype(np.uint8), node_ptr=ptr, n_inside=n_in.astype(np.int16))


def build_graphs(points: np.ndarray, grasps: GraspArray, *, config: GraphConfig = GraphConfig(),
                 compiled: bool = True) -> CSRGraphs:
    """One graph per candidate grasp from a camera-frame scene cloud (P, 3), batched over candidates.

    Graph i belongs to grasps[i]; its nodes are gripper-frame points (q = R^T (p - t)): up to
    config.max_inside FPS-sampled inside points, then up to config.max_outside outside points, with a
    kNN (k = config.k) graph over their union. A candidate with no points in either region gets a
    graph with zero nodes (kept, so rows stay aligned with the candidates). `compiled=False` runs the
    NumPy implementation of the same steps (slower; identical graphs).
    """
    pts, grasps = _check_inputs(points, grasps)
    n = len(grasps)
    if n == 0:
        return CSRGraphs.empty(config.k)
    if len(pts) == 0:
        return CSRGraphs(node_xyz=np.zeros((0, 3)), node_region=np.zeros(0), nbr=np.zeros((0, config.k)), node_ptr=np.zeros(n + 1), n_inside=np.zeros(n))
    index = PointIndex(pts, cell=config.crop_cell, slots=config.crop_slots)
    size = min(config.crop_chunk, -(-n // config.threads))  # at least one chunk per thread
    chunks = [grasps[a:a + size] for a in range(0, n, size)]
    build = _build_chunk if compiled else _build_chunk_numpy
    if config.threads == 1 or len(chunks) == 1:
        parts = [build(index, chunk, config) for chunk in chunks]
    else:  # the kernels and numpy release the GIL; the Open3D search is serialised by the index's lock
        with ThreadPoolExecutor(config.threads) as pool:
            parts = list(pool.map(lambda chunk: build(index, chunk, config), chunks))
    return CSRGraphs.concat(parts)


def _build_chunk(index: PointIndex, chunk: GraspArray, config: GraphConfig) -> CSRGraphs:
    """Graphs of one chunk of candidates with the compiled kernels: crop, FPS of each region, union + kNN,
    fused grasp by grasp (kernels.build_chunk_kernel)."""
    from gtg_data.graphs.kernels import build_chunk_kernel

    boxes, R, c, group, row = _crop_setup(index, chunk, config)
    xyz, region, nbr, ptr, n_in = build_chunk_kernel(
        group, row, index.row_xyz, np.ascontiguousarray(R), np.ascontiguousarray(c), boxes.outer_lo, boxes.outer_hi,
        boxes.inner_lo, boxes.inner_hi, index.rows_flat, len(chunk), config.max_inside, config.max_outside, config.k)
    return CSRGraphs(node_xyz=xyz, node_region=region, nbr=nbr, node_ptr=ptr, n_inside=n_in.astype(np.int16))


def _build_chunk_staged(index: PointIndex, chunk: GraspArray, config: GraphConfig) -> CSRGraphs:
    """_build_chunk as its three compiled stages (crop_regions, fps_regions_kernel, assemble_kernel), each
    tested against its NumPy reference; the fused kernel must equal it."""
    from gtg_data.graphs.kernels import assemble_kernel, fps_regions_kernel

    crop = crop_regions(index, chunk, config)
    g = len(chunk)
    sel_in, sel_out = fps_regions_kernel(crop.planes, crop.starts, crop.inside, config.max_inside, config.max_outside,
                                         np.empty((g, config.max_inside), np.int64),
                                         np.empty((g, config.max_outside), np.int64))
    xyz, region, nbr, ptr, n_in = assemble_kernel(crop.planes, sel_in, sel_out, config.k)
    return CSRGraphs(node_xyz=xyz, node_region=region, nbr=nbr, node_ptr=ptr, n_inside=n_in.astype(np.int16))


def _build_chunk_numpy(index: PointIndex, chunk: GraspArray, config: GraphConfig) -> CSRGraphs:
    """_build_chunk in NumPy (the kernels' reference): padded sub-batches of FPS and kNN."""
    crop = crop_regions_reference(index, chunk, config)
    g = len(chunk)
    idx_in = np.flatnonzero(crop.inside)
    idx_out = np.flatnonzero(crop.outside)
    sel_in = _fps_region(take_planes(crop.planes, idx_in), crop.group[idx_in], g, config.max_inside, config)
    sel_out = _fps_region(take_planes(crop.planes, idx_out), crop.group[idx_out], g, config.max_outside, config)
    sel_in = np.where(sel_in >= 0, idx_in[np.maximum(sel_in, 0)] if len(idx_in) else -1, -1)
    sel_out = np.where(sel_out >= 0, idx_out[np.maximum(sel_out, 0)] if len(idx_out) else -1, -1)
    return _assemble(crop.planes, sel_in, sel_out, config.k, config.knn_batch)


# ----------------------------------------------------------------------------------------------------------
# Plain per-candidate reference (tests and the benchmark baseline): no spatial index, no batching.


def _fps_single(xyz: np.ndarray, m: int) -> np.ndarray:
    """Farthest point sampling of one point set (n, 3) float32; same start and tie rules as fps_planes."""
    n = len(xyz)
    if n == 0 or m == 0:
        return np.zeros(0, np.int64)
    centroid = (xyz.sum(0, dtype=np.float64) / n).astype(np.float32)
    cur = int(np.argmin(sq_dist(xyz, centroid)))
    mind = np.full(n, np.inf, np.float32)
    out = []
    for _ in range(min(m, n)):
        out.append(cur)
        mind = np.minimum(mind, sq_dist(xyz, xyz[cur]))
        mind[cur] = -1.0
        cur = int(np.argmax(mind))
    return np.asarray(out, np.int64)


def _knn_single(xyz: np.ndarray, k: int) -> np.ndarray:
    n = len(xyz)
    if n == 0:
        return np.zeros((0, k), np.int64)
    d2 = sq_dist(xyz[:, None, :], xyz[None, :, :])
    np.fill_diagonal(d2, np.inf)
    order = np.argsort(d2, axis=1, kind="stable")[:, : min(k, n - 1)]
    if n == 1:
        return np.zeros((1, k), np.int64)
    if order.shape[1] < k:
        order = np.concatenate([order, np.repeat(order[:, :1], k - order.shape[1], axis=1)], axis=1)
    return order


def build_graph_single(points: np.ndarray, grasp, *, config: GraphConfig = GraphConfig()) -> CSRGraphs:
    """Reference graph of ONE candidate (a (17,) row or a one-row GraspArray), as a one-graph CSRGraphs."""
    pts, grasps = _check_inputs(points, GraspArray(np.asarray(getattr(grasp, "array", grasp)).reshape(-1, 17)))
    if len(grasps) != 1:
        raise ValueError(f"build_graph_single takes one grasp, got {len(grasps)}")
    boxes = region_boxes(grasps, config)
    q32 = to_gripper_frame(pts, grasps.rotations[0], grasps.translations[0])
    inside, outside = classify_points(q32, boxes.take(np.zeros(len(q32), np.int64)))
    qi, qo = q32[inside], q32[outside]
    xi = qi[_fps_single(qi, config.max_inside)]
    xo = qo[_fps_single(qo, config.max_outside)]
    xyz = np.concatenate([xi, xo])
    region = np.concatenate([np.zeros(len(xi), np.uint8), np.ones(len(xo), np.uint8)])
    nbr = _knn_single(xyz, config.k)
    return CSRGraphs(node_xyz=xyz, node_region=region, nbr=nbr.astype(np.uint8), node_ptr=np.array([0, len(xyz)]), n_inside=np.array([len(xi)]))


def build_graphs_reference(points: np.ndarray, grasps: GraspArray, *, config: GraphConfig = GraphConfig()) -> CSRGraphs:
    """build_graphs done one candidate at a time with build_graph_single (slow; for tests and benchmarks)."""
    grasps = grasps if isinstance(grasps, GraspArray) else GraspArray(grasps)
    return CSRGraphs.concat([build_graph_single(points, grasps.array[i], config=config) for i in range(len(grasps))])
