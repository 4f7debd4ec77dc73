"""Benchmark of gtg_data.candidates: batched GPG vs a plain per-candidate loop, and grasp NMS vs O(n^2).

Scene: a synthetic 1280x720 frame (Kinect intrinsics of the GraspNet example) of 8 primitives on a table,
ray cast with Open3D. The baseline GPG below follows gpg.md §3-§6 one sample and one orientation at a
time (numpy per candidate, Python loops over fingers and deepen steps), as a straightforward port of
GPG's C++ loops would; it runs on the same samples and its candidates are compared with the batched ones.

The compiled kernels are also timed against their references in the same process: the hand search vs
the NumPy search (`search_hands_reference`), the radius normals vs Open3D's `estimate_normals` (on the
synthetic cloud and, when present, the real example frame), and `voxel_downsample_mean` vs its NumPy
reference on the real frame's workspace cloud (3 mm), each with the count of differing results.

Run: python benchmarks/bench_candidates.py [--samples 1000] [--baseline-samples 100] [--example DIR]
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from gtg_data.candidates import (
    CloudConfig,
    GPGConfig,
    cloud_from_depth,
    generate_gpg,
    grasp_nms,
    prepare_cloud,
)
from gtg_data.candidates import gpg as gpg_mod
from gtg_data.candidates import normals as normals_mod
from gtg_data.candidates.cloud import crop_box, voxel_grid, voxel_grid_reference
from gtg_data.candidates.dual import DualCloudConfig, dual_cloud_candidates
from gtg_data.candidates.gpg import local_frames
from gtg_data.candidates.inpaint import inpaint_depth
from gtg_data.candidates.nms import grasp_nms_reference
from gtg_data.candidates.normals import open3d_normals, radius_normals, radius_normals_of
from gtg_data.candidates.raycast import render_depth
from gtg_data.geometry import voxel_downsample_mean, voxel_downsample_mean_reference
from gtg_data.timing import StageTimer

sys.path.insert(0, str(Path(__file__).resolve().parent))
from benchjson import add_json_arg, write_json  # noqa: E402

KEYS = ("samples", "gpg_hypotheses_s", "gpg_baseline_hypotheses_s", "gpg_speedup", "gpg_candidates",
        "gpg_differing", "nms_paper_ms", "nms_grid_vs_bruteforce",
        "gpg_numpy_hypotheses_s", "gpg_numpy_differing", "normals_s", "normals_open3d_s", "normals_differing",
        "real_normals_s", "real_normals_open3d_s", "real_normals_differing",
        "real_voxel_s", "real_voxel_reference_s", "real_voxel_identical",
        "real_voxel_grid_s", "real_voxel_grid_reference_s", "real_voxel_grid_identical",
        "real_inpainted_normals_s", "real_inpainted_normals_fresh_s", "real_inpainted_normals_differing",
        "real_inpainted_reused_fraction", "real_cloud_normals_s")
REPO = Path(__file__).resolve().parent.parent
K = np.array([[631.55, 0, 638.44], [0, 631.21, 366.50], [0, 0, 1]])
H, W = 720, 1280


def scene_meshes(seed=0):
    rng = np.random.default_rng(seed)
    table = trimesh.creation.box((0.8, 0.6, 0.02))
    table.apply_translation((0, 0, 0.61))
    meshes = [table]
    for i in range(8):
        kind = i % 4
        if kind == 0:
            m = trimesh.creation.box(rng.uniform(0.03, 0.08, 3))
        elif kind == 1:
            m = trimesh.creation.cylinder(radius=rng.uniform(0.02, 0.04), height=rng.uniform(0.06, 0.14))
        elif kind == 2:
            m = trimesh.creation.icosphere(subdivisions=3, radius=rng.uniform(0.025, 0.045))
        else:
            m = trimesh.creation.capsule(height=rng.uniform(0.04, 0.1), radius=rng.uniform(0.015, 0.03))
        R = np.eye(4)
        R[:3, :3] = Rotation.random(random_state=seed + i).as_matrix()
        m.apply_transform(R)
        xy = rng.uniform([-0.22, -0.14], [0.22, 0.14])
        m.apply_translation((xy[0], xy[1], 0.60 - m.bounds[1][2] + 0.0))
        meshes.append(m)
    return meshes


def baseline_gpg(cloud, samples, cfg: GPGConfig, frames=None):
    """Plain per-candidate GPG (same algorithm, no batching): list of (sample, k, top, idx, half, full).

    `frames` (sample -> (normal, binormal, axis)) replaces the local frame estimation: on planar patches
    the curvature axis is a degenerate eigenvector, so two correct implementations may pick different
    ones; the agreement check injects the library's frames to compare the hand search itself.
    """
    pts, nrm = cloud.points, cloud.normals
    tree = cKDTree(pts)
    offs = cfg.finger_offsets()
    n = cfg.num_finger_placements
    fw, hd, hh = cfg.finger_width, cfg.hand_depth, cfg.hand_height
    tops = cfg.deepen_tops()
    cos_fc = math.cos(math.radians(cfg.friction_cone_deg))
    out = []
    for s in samples:
        nb = tree.query_ball_point(pts[s], cfg.frame_radius)
        if len(nb) < cfg.min_frame_neighbors:
            continue
        N = nrm[nb]
        M = N.T @ N
        _, V = np.linalg.eigh(M)
        axis, normal = V[:, 0], V[:, 2]
        if axis[np.argmax(np.abs(axis))] < 0:  # the same sign convention as gtg_data
            axis = -axis
        if normal @ N.sum(axis=0) < 0:
            normal = -normal
        binormal = np.cross(axis, normal)
        if frames is not None:
            normal, binormal, axis = frames[int(s)]
        F = np.stack([normal, binormal, axis], axis=1)
        hood = tree.query_ball_point(pts[s], cfg.hand_radius)
        P = pts[hood] - pts[s]
        PN = nrm[hood]
        for k, th in enumerate(cfg.angles):
            Rz = np.array([[math.cos(th), -math.sin(th), 0], [math.sin(th), math.cos(th), 0], [0, 0, 1]])
            Hm = F @ np.diag([-1.0, 1.0, -1.0]) @ Rz
            q = P @ Hm
            crop = np.abs(q[:, 2]) < hh
            q, qn = q[crop], PN[crop] @ Hm
            if len(q) == 0:
                continue
            top = tops[0]
            if np.any(q[:, 0] < top - hd):
                continue
            C = q[q[:, 0] < top]
            if len(C) == 0:
                continue
            free = [not np.any((C[:, 1] > offs[j]) & (C[:, 1] < offs[j] + fw)) for j in range(2 * n)]
            feas = [i for i in range(n) if free[i] and free[n + i]]
            if not feas:
                continue
            idx = feas[math.ceil(len(feas) / 2) - 1]
            for t_new in tops[1:]:
                if np.any(q[:, 0] < t_new - hd):
                    break
                Cn = q[q[:, 0] < t_new]
                inl = np.any((Cn[:, 1] > offs[idx]) & (Cn[:, 1] < offs[idx] + fw))
                inr = np.any((Cn[:, 1] > offs[n + idx]) & (Cn[:, 1] < offs[n + idx] + fw))
                if inl or inr:
                    break
                top = t_new
            left, right = offs[idx] + fw, offs[n + idx]
            close = (q[:, 0] > top - hd) & (q[:, 0] < top) & (q[:, 1] > left) & (q[:, 1] < right)
            if not close.any():
                continue
            cq, cn = q[close], qn[close]
            lv = (-cn[:, 1] > cos_fc) & (cq[:, 1] < cq[:, 1].min() + cfg.extremal_thresh)
            rv = (cn[:, 1] > cos_fc) & (cq[:, 1] > cq[:, 1].max() - cfg.extremal_thresh)
            half = bool(lv.any() or rv.any())
            full = False
            if lv.any() and rv.any():
                L, R = cq[lv], cq[rv]
                xh, xl = min(L[:, 0].max(), R[:, 0].max()), max(L[:, 0].min(), R[:, 0].min())
                zh, zl = min(L[:, 2].max(), R[:, 2].max()), max(L[:, 2].min(), R[:, 2].min())

                def inside(A, xl=xl, xh=xh, zl=zl, zh=zh):
                    return int(np.sum((A[:, 0] >= xl) & (A[:, 0] <= xh) & (A[:, 2] >= zl) & (A[:, 2] <= zh)))

                full = inside(L) >= cfg.min_viable and inside(R) >= cfg.min_viable
            out.append((int(s), k, top, idx, half, full))
    return out


def time_normals(points, repeats):
    """(kernel s, Open3D s, rows not bit-equal): best of `repeats`, interleaved."""
    radius_normals(points[:2000], 0.03)  # compiled (or loaded from the cache) outside the timing
    dt_k = dt_o = np.inf
    for _ in range(repeats):
        t = time.perf_counter()
        mine, _ = radius_normals(points, 0.03)
        dt_k = min(dt_k, time.perf_counter() - t)
        t = time.perf_counter()
        ref = open3d_normals(points, 0.03)
        dt_o = min(dt_o, time.perf_counter() - t)
    return dt_k, dt_o, int((mine != ref).any(axis=1).sum())


def real_frame_figures(example: Path, repeats: int) -> dict:
    """Normals and voxel_downsample_mean on the real example frame (skipped when it is absent)."""
    if not (example / "meta.mat").is_file():
        print(f"real frame: {example} not present, skipped")
        return {}
    from gtg_data.graspnet import load_frame_dir

    frame = load_frame_dir(example)
    cfg = CloudConfig()
    pts = cloud_from_depth(frame.depth, frame.intrinsics, frame.workspace_mask)
    pts = voxel_grid(pts[crop_box(pts, cfg.workspace_min, cfg.workspace_max)], cfg.voxel_size, cfg.voxel_output)
    dt_k, dt_o, diff = time_normals(pts, repeats)
    print(f"real frame normals ({len(pts)} points, 3 cm): kernel {dt_k:.3f} s, Open3D {dt_o:.3f} s "
          f"({dt_o / dt_k:.1f}x), {diff} rows not bit-equal")
    ws = np.asarray(frame.point_cloud(mask="workspace").points, np.float32)
    voxel_downsample_mean(ws[:1000], 0.003)
    dt_v = dt_r = np.inf
    for _ in range(repeats):
        t = time.perf_counter()
        got = voxel_downsample_mean(ws, 0.003)
        dt_v = min(dt_v, time.perf_counter() - t)
        t = time.perf_counter()
        ref = voxel_downsample_mean_reference(ws, 0.003)
        dt_r = min(dt_r, time.perf_counter() - t)
    same = got.tobytes() == ref.tobytes()
    print(f"real frame voxel_downsample_mean ({len(ws)} -> {len(got)} points, 3 mm): kernel {dt_v * 1000:.1f} ms, "
          f"NumPy reference {dt_r * 1000:.0f} ms ({dt_r / dt_v:.0f}x), identical: {same}")
    fig = dict(real_normals_s=dt_k, real_normals_open3d_s=dt_o, real_normals_differing=diff,
               real_voxel_s=dt_v, real_voxel_reference_s=dt_r, real_voxel_identical=same)
    fig.update(real_frame_cloud_figures(frame, cfg, repeats))
    return fig


def real_frame_cloud_figures(frame, cfg: CloudConfig, repeats: int) -> dict:
    """The real frame's two GPG clouds: voxel_grid vs its NumPy reference, the inpainted cloud's normals
    reusing the raw cloud's estimate vs estimated afresh, and the whole "cloud + normals" stage of
    dual_cloud_candidates (both clouds: back-projection, crop, voxel grid, normals)."""
    K, mask = frame.intrinsics, frame.workspace_mask
    raw_pts = cloud_from_depth(frame.depth, K, mask)
    raw_pts = raw_pts[crop_box(raw_pts, cfg.workspace_min, cfg.workspace_max)]
    filled, _ = inpaint_depth(frame.depth, mask)
    inp_pts = cloud_from_depth(filled, K, mask)
    inp_pts = inp_pts[crop_box(inp_pts, cfg.workspace_min, cfg.workspace_max)]
    dt_g = dt_gr = dt_reuse = dt_fresh = dt_stage = np.inf
    raw_vox = voxel_grid(raw_pts, cfg.voxel_size, cfg.voxel_output)
    inp_vox = voxel_grid(inp_pts, cfg.voxel_size, cfg.voxel_output)
    raw_est = radius_normals_of(raw_vox, cfg.normal_radius)
    for _ in range(repeats):
        t = time.perf_counter()
        got = voxel_grid(raw_pts, cfg.voxel_size, cfg.voxel_output)
        dt_g = min(dt_g, time.perf_counter() - t)
        t = time.perf_counter()
        ref = voxel_grid_reference(raw_pts, cfg.voxel_size, cfg.voxel_output)
        dt_gr = min(dt_gr, time.perf_counter() - t)
        t = time.perf_counter()
        reused = radius_normals_of(inp_vox, cfg.normal_radius, previous=raw_est)
        dt_reuse = min(dt_reuse, time.perf_counter() - t)
        t = time.perf_counter()
        fresh = radius_normals_of(inp_vox, cfg.normal_radius)
        dt_fresh = min(dt_fresh, time.perf_counter() - t)
        timer = StageTimer()
        dual_cloud_candidates(frame.depth, K, mask, config=DualCloudConfig(cloud=cfg), seed=0, timer=timer)
        dt_stage = min(dt_stage, timer.seconds["cloud + normals"])
    same = got.tobytes() == ref.tobytes()
    differing = int((reused.normals != fresh.normals).any(axis=1).sum() + (reused.counts != fresh.counts).sum())
    # the rows the reuse run keeps from the raw cloud instead of estimating them
    r = cfg.normal_radius
    share = float(np.mean(normals_mod._reusable_rows(inp_vox, r, normals_mod.sqrt_le_bound(r), raw_est)[0] >= 0))
    print(f"real frame voxel_grid ({len(raw_pts)} -> {len(got)} points, 3 mm): compiled {dt_g * 1000:.1f} ms, "
          f"NumPy reference {dt_gr * 1000:.0f} ms ({dt_gr / dt_g:.1f}x), identical: {same}")
    print(f"real frame inpainted-cloud normals ({len(inp_vox)} points, {share:.0%} kept from the raw cloud): "
          f"reusing the raw estimate {dt_reuse:.3f} s, afresh {dt_fresh:.3f} s ({dt_fresh / dt_reuse:.1f}x), "
          f"{differing} differing")
    print(f"real frame 'cloud + normals' of dual_cloud_candidates (both clouds): {dt_stage:.3f} s")
    return dict(real_voxel_grid_s=dt_g, real_voxel_grid_reference_s=dt_gr, real_voxel_grid_identical=same,
                real_inpainted_normals_s=dt_reuse, real_inpainted_normals_fresh_s=dt_fresh,
                real_inpainted_normals_differing=differing, real_inpainted_reused_fraction=share,
                real_cloud_normals_s=dt_stage)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--samples", type=int, default=1000)
    ap.add_argument("--baseline-samples", type=int, default=100)
    ap.add_argument("--nms", type=int, default=20000)
    ap.add_argument("--nms-ref", type=int, default=2000)
    ap.add_argument("--repeats", type=int, default=3, help="timing runs of each GPG implementation (best is kept)")
    ap.add_argument("--example", type=Path, default=REPO.parent / "shared" / "data" / "graspnet_example",
                    help="the GraspNet example frame folder (default ../shared/data/graspnet_example)")
    add_json_arg(ap)
    args = ap.parse_args()
    fig = {"samples": args.samples}

    t0 = time.perf_counter()
    depth = render_depth(scene_meshes(), K, H, W)
    pts = cloud_from_depth(depth, K)
    t1 = time.perf_counter()
    cloud = prepare_cloud(pts, CloudConfig())
    t2 = time.perf_counter()
    print(f"scene: {W}x{H}, {len(pts)} points -> {len(cloud)} after 3 mm voxel grid "
          f"(render {t1 - t0:.2f} s, prepare_cloud incl. normals {t2 - t1:.2f} s)")
    dt_k, dt_o, diff = time_normals(cloud.points, args.repeats)
    print(f"normals ({len(cloud)} points, 3 cm): kernel {dt_k:.3f} s, Open3D {dt_o:.3f} s ({dt_o / dt_k:.1f}x), "
          f"{diff} rows not bit-equal (a noise-free render: most points have distance ties, so Open3D's own "
          f"pass is used)")
    fig.update(normals_s=dt_k, normals_open3d_s=dt_o, normals_differing=diff)
    fig.update(real_frame_figures(args.example, args.repeats))

    cfg = GPGConfig(num_samples=args.samples)
    rng = np.random.default_rng(0)
    samples = rng.choice(len(cloud), args.samples, replace=False)
    sub = samples[: args.baseline_samples]
    generate_gpg(cloud, cfg, sample_indices=samples[:50])  # warm-up
    # The machine may be shared: both implementations run --repeats times, interleaved, and the best
    # time of each is reported (the ratio is taken between figures of the same run).
    dt_fast = dt_base = np.inf
    for _ in range(args.repeats):
        t = time.perf_counter()
        cs = generate_gpg(cloud, cfg, sample_indices=samples)
        dt_fast = min(dt_fast, time.perf_counter() - t)
        t = time.perf_counter()
        ref = baseline_gpg(cloud, sub, cfg)
        dt_base = min(dt_base, time.perf_counter() - t)
    # the NumPy hand search (the compiled kernel's reference), same samples
    search = gpg_mod.search_hands
    gpg_mod.search_hands = gpg_mod.search_hands_reference
    try:
        t = time.perf_counter()
        cs_np = generate_gpg(cloud, cfg, sample_indices=samples)
        dt_np = time.perf_counter() - t
    finally:
        gpg_mod.search_hands = search
    np_diff = int(len(cs_np) != len(cs) or cs_np.grasps.array.tobytes() != cs.grasps.array.tobytes())
    hyp = args.samples * cfg.num_orientations
    print(f"NumPy GPG   : {len(cs_np)} candidates in {dt_np:.3f} s = {hyp / dt_np:,.0f} hypotheses/s "
          f"(the compiled search is {dt_np / dt_fast:.1f}x faster; identical candidates: {not np_diff})")
    fig.update(gpg_numpy_hypotheses_s=hyp / dt_np, gpg_numpy_differing=np_diff)
    print(f"batched GPG : {args.samples} samples x {cfg.num_orientations} orientations = {hyp} hypotheses -> "
          f"{len(cs)} candidates in {dt_fast:.3f} s = {hyp / dt_fast:,.0f} hypotheses/s, {len(cs) / dt_fast:,.0f} candidates/s")
    hyp_b = len(sub) * cfg.num_orientations
    print(f"loop GPG    : {len(sub)} samples -> {len(ref)} candidates in {dt_base:.3f} s = {hyp_b / dt_base:,.0f} hypotheses/s, "
          f"{len(ref) / dt_base:,.0f} candidates/s")
    print(f"speed-up (hypotheses/s): {(hyp / dt_fast) / (hyp_b / dt_base):.1f}x  (best of {args.repeats})")
    fig.update(gpg_hypotheses_s=hyp / dt_fast, gpg_baseline_hypotheses_s=hyp_b / dt_base,
               gpg_speedup=(hyp / dt_fast) / (hyp_b / dt_base), gpg_candidates=len(cs))
    # Agreement: the defaults, and 20 placements per side (overlapping fingers, the general finger test).
    differing = 0
    for check in (cfg, GPGConfig(num_samples=args.samples, num_finger_placements=20)):
        fast_sub = generate_gpg(cloud, check, sample_indices=sub)
        fn, fb, fa, _ = local_frames(cloud, sub, check)
        ref = baseline_gpg(cloud, sub, check, frames={int(s): (fn[i], fb[i], fa[i]) for i, s in enumerate(sub)})
        p = fast_sub.provenance
        mine = set(zip(p["sample_index"].tolist(), p["orientation_index"].tolist(),
                       np.round(p["top"].astype(np.float64) * 1e4).astype(int).tolist(), p["placement_index"].tolist(),
                       p["antipodal_half"].tolist(), p["antipodal_full"].tolist()))
        theirs = {(s, k, int(round(top * 1e4)), i, h, f) for s, k, top, i, h, f in ref}
        differing += len(mine ^ theirs) + (len(mine) != len(fast_sub))
        print(f"agreement with the loop baseline on {len(sub)} samples ({check.num_finger_placements} placements/side): "
              f"{len(mine & theirs)} identical, {len(mine ^ theirs)} differing candidates")

    rng = np.random.default_rng(1)
    n = args.nms
    a = np.zeros((n, 17), np.float32)
    a[:, 0] = rng.random(n)
    a[:, 13:16] = rng.uniform([-0.25, -0.15, 0.45], [0.25, 0.15, 0.6], (n, 3))
    a[:, 4:13] = Rotation.random(n, random_state=2).as_matrix().reshape(n, 9)
    for tt, rr in ((0.03, 30.0), (0.005, 1.0)):
        t = time.perf_counter()
        kept = grasp_nms(a, tt, np.deg2rad(rr))
        dt = time.perf_counter() - t
        print(f"grasp_nms   : {n} grasps ({tt * 1000:g} mm, {rr:g} deg) -> {len(kept)} kept in {dt * 1000:.0f} ms")
        fig["nms_paper_ms"] = dt * 1000  # the last pair is the paper's 5 mm / 1 deg
    m = args.nms_ref
    t = time.perf_counter()
    kept_ref = grasp_nms_reference(a[:m], 0.03, np.deg2rad(30))
    dt_ref = time.perf_counter() - t
    t = time.perf_counter()
    kept_fast = grasp_nms(a[:m], 0.03, np.deg2rad(30))
    dt_f = time.perf_counter() - t
    assert np.array_equal(kept_ref, kept_fast)
    print(f"NMS on {m}: brute force {dt_ref:.2f} s, grid {dt_f * 1000:.1f} ms, ratio {dt_ref / dt_f:.0f}x (identical result); "
          f"brute force at {n} extrapolated (n^2): {dt_ref * (n / m) ** 2:.0f} s")
    fig.update(gpg_differing=differing, nms_grid_vs_bruteforce=dt_ref / dt_f)
    write_json(args.json, "candidates", fig, KEYS)
    normals_diff = (fig["normals_differing"] + (fig.get("real_normals_differing") or 0)
                    + (fig.get("real_inpainted_normals_differing") or 0))
    if differing or np_diff or normals_diff or False in (fig.get("real_voxel_identical"),
                                                         fig.get("real_voxel_grid_identical")):
        raise SystemExit(f"FAILED: {differing} candidates differ between the batched GPG and the loop baseline "
                         f"(compiled vs NumPy search differ: {bool(np_diff)}; normals not bit-equal to Open3D: "
                         f"{normals_diff}; voxel identical: "
                         f"{fig.get('real_voxel_identical')}, {fig.get('real_voxel_grid_identical')})")


if __name__ == "__main__":
    main()
