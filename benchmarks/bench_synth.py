"""Benchmark of `gtg-data synth`: wall time of one scene (2 cameras x 4 frames), with its stages, and two
ratios against plain baselines run in the same process:

- stable poses: our vectorised stable-face rule vs trimesh.poses.compute_stable_poses (the plain library call);
- rendering: one cast_rays call per image (depth, label, shaded rgb) vs a plain per-object loop that casts
  every image's rays once per object mesh and keeps the nearest hit (what one would write without a
  multi-geometry scene).

Run: python benchmarks/bench_synth.py [--frames 4] [--seed 0]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import open3d as o3d
import trimesh

from gtg_data.graspnet import IMAGE_SIZE, intrinsic_matrix
from gtg_data.synth import SynthConfig, make_model, synthesize
from gtg_data.synth.cameras import look_at
from gtg_data.synth.placement import stable_poses
from gtg_data.synth.render import SceneRenderer


def _timed(fn, *args, **kwargs):
    t = time.perf_counter()
    out = fn(*args, **kwargs)
    return time.perf_counter() - t, out


def render_per_object(meshes, poses, config, T: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Plain baseline: one single-mesh scene per object (and the table), nearest hit kept per pixel."""
    W, H = IMAGE_SIZE
    u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    d = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], axis=-1).reshape(-1, 3) @ T[:3, :3].T
    rays = o3d.core.Tensor(np.hstack([np.broadcast_to(T[:3, 3], d.shape), d]).astype(np.float32))
    best = np.full(len(d), np.inf, np.float32)
    table = trimesh.creation.box((*config.table_size, config.table_thickness))
    table.apply_translation([0, 0, -config.table_thickness / 2])
    items = [(table, np.eye(4))] + [(meshes[i], poses[i]) for i in meshes]
    for mesh, pose in items:
        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(SceneRenderer._o3d(trimesh.transform_points(mesh.vertices, pose), mesh.faces))
        best = np.minimum(best, scene.cast_rays(rays)["t_hit"].numpy())
    return np.where(np.isfinite(best), best, 0).reshape(H, W)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=4)
    ap.add_argument("--seed", type=int, default=0)
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from benchjson import add_json_arg, write_json

    add_json_arg(ap)
    args = ap.parse_args()
    config = SynthConfig()

    with tempfile.TemporaryDirectory() as tmp:
        dt, _ = _timed(synthesize, Path(tmp), num_scenes=1, frames=args.frames, seed=args.seed,
                       cameras=("kinect", "realsense"), noise=True, config=config)
        size = sum(p.stat().st_size for p in Path(tmp).rglob("*") if p.is_file()) / 2**20
    print(f"one scene, 2 cameras x {args.frames} frames, noise on: {dt:.2f} s ({dt / (2 * args.frames):.2f} s/image "
          f"incl. models and placement), {size:.1f} MiB written")

    models = {i: make_model(i, args.seed, config)[1] for i in range(11)}  # one per family
    t_ours = sum(_timed(stable_poses, m)[0] for m in models.values())
    t_base_poses = sum(_timed(trimesh.poses.compute_stable_poses, m, n_samples=1, sigma=0.0)[0]
                       for m in models.values())
    print(f"stable poses, 11 models: ours {t_ours:.3f} s, trimesh.compute_stable_poses {t_base_poses:.3f} s, "
          f"speed-up x{t_base_poses / t_ours:.1f}")

    poses = {}
    for k, i in enumerate(models):
        a = 2 * np.pi * k / len(models)
        poses[i] = np.eye(4)
        poses[i][:3, 3] = [0.12 * np.cos(a), 0.12 * np.sin(a), 0.08]
    renderer = SceneRenderer(models, poses, config)
    K = intrinsic_matrix("kinect")
    T = look_at([0.35, 0.2, 0.4], [0, 0, 0.03])
    renderer.render(T, K)  # warm the ray cache
    t_img = min(_timed(renderer.render, T, K)[0] for _ in range(3))
    t_base, d_base = _timed(render_per_object, models, poses, config, T, K)
    d_img = renderer.render(T, K).depth
    assert np.allclose(d_img, d_base, atol=1e-5)
    print(f"render 1280x720: one multi-geometry cast (depth+label+rgb) {t_img:.3f} s; plain per-object casts "
          f"(depth only) {t_base:.3f} s; speed-up x{t_base / t_img:.1f}")
    write_json(args.json, "synth", {"s_per_image": dt / (2 * args.frames), "stable_poses_speedup": t_base_poses / t_ours,
                                    "render_s": t_img, "render_speedup": t_base / t_img},
               ("s_per_image", "stable_poses_speedup", "render_s", "render_speedup"))


if __name__ == "__main__":
    main()
