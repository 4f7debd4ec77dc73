"""Benchmark of `gtg-data mismatch`: original labels recomputed per second on one scene.

Builds one synthesized scene (gtg_data.synth, kinect, F frames) and gives its objects dense labels with
random scores (points on the model surfaces, GraspNet's angle/depth bins, 20 % scene collisions), so the
benchmark does not depend on the (slow) dense-label writer. Then runs the analysis with the full-body
gripper on N sampled grasps x F frames:

  * baseline: the plain loop in this process (no dask), the same library code;
  * dask LocalCluster with 1 worker and with 2 workers (scene x frame units).

It also times the dense-label expansion against a plain per-grasp Python loop over dense_to_grasps.
Prints grasps/s and ratios against the in-process baseline. Usage:
    python benchmarks/bench_mismatch.py [--sample 2000] [--frames 4] [--objects 5]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def random_dense_labels(root: Path, scene_id: int, seed: int, points_per_object: int) -> None:
    """grasp_label/XXX_labels.npz and collision_labels.npz with random scores for the objects of a scene."""
    from gtg_data.graspnet import GraspNetRoot

    rng = np.random.default_rng(seed)
    gn = GraspNetRoot(root)
    scene = gn.scene(scene_id)
    (root / "grasp_label").mkdir(exist_ok=True)
    masks = []
    for oid in scene.object_ids:
        mesh = gn.model(oid).mesh
        pts = mesh.sample(points_per_object, seed=int(rng.integers(1 << 31))).astype(np.float32)
        n = len(pts)
        offsets = np.empty((n, 300, 12, 4, 3), np.float32)
        offsets[..., 0] = (np.arange(12) * np.pi / 12)[None, None, :, None]
        offsets[..., 1] = ((np.arange(4) + 1) * 0.01)[None, None, None, :]
        offsets[..., 2] = rng.uniform(0.01, 0.1, size=(n, 300, 12, 4))
        scores = rng.choice(np.r_[-1.0, np.arange(1, 11) / 10], size=(n, 300, 12, 4)).astype(np.float32)
        path = root / "grasp_label" / f"{oid:03d}_labels.npz"
        np.savez_compressed(path, points=pts, offsets=offsets, scores=scores, collision=np.zeros(scores.shape, bool))
        masks.append(rng.random(scores.shape) < 0.2)
    cl = root / "collision_label" / f"scene_{scene_id:04d}"
    cl.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(cl / "collision_labels.npz", *masks)


def bench_expand(n: int = 2000) -> tuple[float, float]:
    """(vectorised, per-grasp loop) expansion rates in grasps/s on random dense labels."""
    from gtg_data.analysis.expand import expand_entries
    from gtg_data.graspnet.approach_views import dense_to_grasps

    rng = np.random.default_rng(0)
    npts = 50
    points = rng.normal(size=(npts, 3)).astype(np.float32) * 0.05
    offsets = rng.random((npts, 300, 12, 4, 3)).astype(np.float32) * 0.05
    scores = rng.random((npts, 300, 12, 4)).astype(np.float32)
    e = (rng.integers(0, npts, n), rng.integers(0, 300, n), rng.integers(0, 12, n), rng.integers(0, 4, n))
    t0 = time.perf_counter()
    vec = expand_entries(points, offsets, scores, object_id=1, entries=e).array
    t_vec = time.perf_counter() - t0
    t0 = time.perf_counter()
    loop = np.concatenate([dense_to_grasps(points, offsets, scores, pose=np.eye(4), point_idx=e[0][i:i + 1], view_idx=e[1][i:i + 1],
                                           angle_idx=e[2][i:i + 1], depth_idx=e[3][i:i + 1], object_id=1) for i in range(n)])
    t_loop = time.perf_counter() - t0
    assert np.allclose(vec, loop, atol=1e-6)
    return n / t_vec, n / t_loop


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sample", type=int, default=2000, help="grasps sampled per scene")
    ap.add_argument("--frames", type=int, default=4, help="frames of the scene (one dask task each)")
    ap.add_argument("--objects", type=int, default=5, help="objects in the scene")
    ap.add_argument("--points", type=int, default=60, help="dense-label points per object")
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from benchjson import add_json_arg, write_json

    add_json_arg(ap)
    args = ap.parse_args()

    import os

    from gtg_data.analysis import MismatchConfig, run_mismatch
    from gtg_data.synth import SynthConfig, synthesize

    print(f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f} (other load skews the worker scaling)")

    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "root"
        t0 = time.perf_counter()
        synthesize(root, num_scenes=1, frames=args.frames, seed=0, cameras=("kinect",),
                   config=SynthConfig(min_objects=args.objects, max_objects=args.objects))
        random_dense_labels(root, 0, 0, args.points)
        print(f"setup: 1 scene, {args.objects} objects, {args.frames} frames, {args.points} label points/object "
              f"({time.perf_counter() - t0:.1f} s)")
        cfg = MismatchConfig(sample=args.sample, sampling="uniform", seed=0)
        frames = list(range(args.frames))
        rates = {}
        for name, workers in (("in-process (baseline)", None), ("dask, 1 worker", 1), ("dask, 2 workers", 2)):
            t0 = time.perf_counter()
            s = run_mismatch(root, [0], Path(tmp) / f"out_{workers}", frames=frames, gripper="full_body",
                             config=cfg, workers=workers)
            wall = time.perf_counter() - t0
            rates[name] = s["grasps"] / wall
            print(f"{name:24s}: {s['grasps']} grasps in {wall:6.2f} s = {rates[name]:7.0f} grasps/s wall "
                  f"(incl. cluster start-up), {s['grasps'] / s['task_seconds']:7.0f} grasps/task-second; "
                  f"originally valid found colliding: {100 * (s['originally_valid']['share_colliding'] or 0):.1f} %")
        base = rates["in-process (baseline)"]
        for name, r in rates.items():
            print(f"ratio {name:24s} / baseline: {r / base:5.2f}")
    vec, loop = bench_expand()
    print(f"expansion: vectorised {vec:,.0f} grasps/s, per-grasp loop {loop:,.0f} grasps/s, ratio {vec / loop:.0f}x")
    write_json(args.json, "mismatch", {
        "grasps_s_in_process": base, "grasps_s_dask_1": rates["dask, 1 worker"],
        "grasps_s_dask_2": rates["dask, 2 workers"], "expand_grasps_s": vec, "expand_loop_grasps_s": loop,
        "expand_speedup": vec / loop}, ("grasps_s_in_process", "grasps_s_dask_1", "grasps_s_dask_2",
                                        "expand_grasps_s", "expand_loop_grasps_s", "expand_speedup"))


if __name__ == "__main__":
    main()
