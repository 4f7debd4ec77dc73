"""Graph stage throughput: batched build_graphs vs the per-candidate loop (build_graph_single), same run.

The batched builder runs its compiled kernels; its NumPy form (build_graphs(compiled=False), the kernels'
reference) is timed on 1 thread beside it, and all outputs are checked equal.

Synthetic scene: ~50k points (a table plane with boxes and cylinders on it), 2,000 grasps at surface
points with random orientations. The baseline runs on the first --baseline-n candidates (it is slow)
and its rate is compared per graph; both outputs are checked equal on that subset. The batched builder
runs --repeat times per GraphConfig.threads value (the machine may be shared: read the ratios).

    python benchmarks/bench_graphs.py [--points 50000] [--grasps 2000] [--baseline-n 200] [--threads 1 2]
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from gtg_data.graphs import GraphConfig, build_graphs, build_graphs_reference
from gtg_data.grasp import GraspArray

sys.path.insert(0, str(Path(__file__).resolve().parent))
from benchjson import add_json_arg, write_json  # noqa: E402

KEYS = ("grasps", "graphs_s_1_thread", "graphs_s_2_threads", "graphs_s_baseline", "speedup_best",
        "identical_to_reference", "identical_across_threads", "mean_nodes", "speedup_1_thread",
        "graphs_s_numpy_1_thread", "identical_to_numpy")


def synthetic_scene(n_points: int, rng) -> np.ndarray:
    """Camera-frame cloud: a table plane at z ~ 0.7 m plus a few boxes and cylinders, ~n_points points."""
    n_table = n_points // 2
    table = np.c_[rng.uniform(-0.35, 0.35, n_table), rng.uniform(-0.25, 0.25, n_table), np.full(n_table, 0.7)]
    objs = []
    per = (n_points - n_table) // 8
    for _ in range(8):
        cx, cy = rng.uniform(-0.25, 0.25), rng.uniform(-0.18, 0.18)
        h = rng.uniform(0.03, 0.12)
        if rng.random() < 0.5:  # box top and front faces
            sx, sy = rng.uniform(0.03, 0.08, 2)
            top = np.c_[cx + rng.uniform(-sx, sx, per // 2), cy + rng.uniform(-sy, sy, per // 2), np.full(per // 2, 0.7 - h)]
            front = np.c_[cx + rng.uniform(-sx, sx, per - per // 2), np.full(per - per // 2, cy - sy),
                          0.7 - rng.uniform(0, h, per - per // 2)]
            objs += [top, front]
        else:  # cylinder side facing the camera
            r = rng.uniform(0.02, 0.05)
            a = rng.uniform(np.pi, 2 * np.pi, per)
            objs.append(np.c_[cx + r * np.cos(a), cy + r * np.sin(a), 0.7 - rng.uniform(0, h, per)])
    pts = np.concatenate([table, *objs]) + rng.normal(scale=0.001, size=(n_table + sum(map(len, objs)), 3))
    return pts.astype(np.float32)


def random_grasps(points: np.ndarray, n: int, rng) -> GraspArray:
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    R = np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
    ], 1)
    t = points[rng.integers(0, len(points), n)]
    return GraspArray.from_components(R, t, widths=rng.uniform(0.02, 0.1, n), depths=0.02, heights=0.02)


def _timed(fn, repeat: int) -> tuple[float, float, object]:
    """(best, median) wall time of fn() over `repeat` runs, and its last result."""
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), float(np.median(times)), out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--points", type=int, default=50_000)
    ap.add_argument("--grasps", type=int, default=2_000)
    ap.add_argument("--baseline-n", type=int, default=200, help="candidates for the slow per-candidate baseline")
    ap.add_argument("--repeat", type=int, default=3, help="timed runs of the batched builder (best and median shown)")
    ap.add_argument("--threads", type=int, nargs="*", default=[1, 2], help="GraphConfig.threads values to time")
    ap.add_argument("--seed", type=int, default=0)
    add_json_arg(ap)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    pts = synthetic_scene(args.points, rng)
    grasps = random_grasps(pts, args.grasps, rng)
    cfg = GraphConfig()
    build_graphs(pts, grasps[:50], config=cfg)  # warm-up (imports, Open3D)
    results = {}
    for threads in args.threads:
        c = replace(cfg, threads=threads)
        results[threads] = _timed(lambda c=c: build_graphs(pts, grasps, config=c), args.repeat)
    batched = results[args.threads[0]][2]
    same_threads = all(r[2].equals(batched) for r in results.values())
    c1 = replace(cfg, threads=1)
    t_np, med_np, numpy_out = _timed(lambda: build_graphs(pts, grasps, config=c1, compiled=False), max(1, args.repeat - 1))
    same_numpy = numpy_out.equals(batched)
    nb = min(args.baseline_n, args.grasps)
    t_ref, _, ref = _timed(lambda: build_graphs_reference(pts, grasps[:nb], config=cfg), 1)
    same = batched.take(np.arange(nb)).equals(ref)
    rate_r = nb / t_ref
    print(f"scene: {len(pts):,} points, {args.grasps:,} candidates; mean nodes/graph {batched.num_nodes.mean():.1f} "
          f"(inside {batched.n_inside.mean():.1f})")
    for threads, (best, med, _) in results.items():
        print(f"batched build_graphs, threads={threads}: {best:6.2f} s  {args.grasps / best:8.1f} graphs/s "
              f"(median of {args.repeat}: {args.grasps / med:8.1f})  speed-up {args.grasps / best / rate_r:5.1f}x")
    print(f"batched, NumPy form, threads=1:  {t_np:6.2f} s  {args.grasps / t_np:8.1f} graphs/s  "
          f"speed-up {args.grasps / t_np / rate_r:5.1f}x")
    print(f"per-candidate loop ({nb:>5}):       {t_ref:6.2f} s  {rate_r:8.1f} graphs/s")
    print(f"outputs identical to the per-candidate reference on the baseline subset: {same}; "
          f"identical across thread counts: {same_threads}; identical to the NumPy form: {same_numpy}")
    rates = {t: args.grasps / r[0] for t, r in results.items()}
    write_json(args.json, "graphs", {
        "grasps": args.grasps, "graphs_s_1_thread": rates.get(1), "graphs_s_2_threads": rates.get(2),
        "graphs_s_baseline": rate_r, "speedup_best": max(rates.values()) / rate_r, "identical_to_reference": same,
        "identical_across_threads": same_threads, "mean_nodes": float(batched.num_nodes.mean()),
        "speedup_1_thread": rates[1] / rate_r if 1 in rates else None,
        "graphs_s_numpy_1_thread": args.grasps / t_np, "identical_to_numpy": same_numpy}, KEYS)


if __name__ == "__main__":
    main()
