"""The official evaluator on a synthesized root: graspnetAPI's own `GraspNetEval(...).eval_scene` vs `gtg-data evaluate`.

Interop check for issue 11: a root written by `gtg_data.synth` (textured.obj, nontextured.ply, textured.sdf per
model; 256 annotated frames per camera, which eval_scene loops over) must load and evaluate in graspnetAPI
1.2.11 without any file added by hand, and give the same accuracy tensor as our evaluator.

The dump: GPG candidates of frame 0, moved into every other frame's camera with camera_poses.npy (the scene
is static), --per-frame of them per frame (a seeded mix of collision-free and colliding ones) with distinct
confidences (no ties), in graspnet-baseline's layout DUMP/scene_XXXX/<camera>/NNNN.npy. Both sides read the
same files. Runs where a side environment with graspnetAPI exists (see agree_graspnetapi.py), else says so
and exits 0.

Usage: python benchmarks/official_eval_scene.py [--objects 4] [--per-frame 8] [--frames 256] [--json F]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from agree_graspnetapi import SIDE, side_python  # noqa: E402

from gtg_data.candidates import DualCloudConfig, dual_cloud_candidates  # noqa: E402
from gtg_data.graspnet import GraspNetRoot  # noqa: E402
from gtg_data.labels import LabelConfig, SceneModel, relabel  # noqa: E402
from gtg_data.synth import SynthConfig, synthesize  # noqa: E402


def move_grasps(a: np.ndarray, T: np.ndarray) -> np.ndarray:
    """GraspNet (N, 17) rows moved by the rigid transform T (4x4): rotation R -> T_R R, translation t -> T t."""
    out = a.copy()
    R = a[:, 4:13].reshape(-1, 3, 3)
    out[:, 4:13] = np.einsum("ij,njk->nik", T[:3, :3], R).reshape(-1, 9)
    out[:, 13:16] = a[:, 13:16] @ T[:3, :3].T + T[:3, 3]
    return out


def write_dump(root: Path, dump: Path, camera: str, per_frame: int, seed: int) -> int:
    """Frame 0's GPG candidates in every frame's camera, per_frame of them per frame; returns the grasp count."""
    r = GraspNetRoot(root)
    cam = r.scene(0).camera(camera)
    f0 = cam.frame(0)
    cands = dual_cloud_candidates(f0.depth, f0.intrinsics, f0.workspace_mask, config=DualCloudConfig(), seed=seed).grasps
    lab = relabel(cands, SceneModel.from_frame(f0, r), LabelConfig())
    free = np.nonzero(~lab.collision & ~lab.empty)[0]
    other = np.nonzero(lab.collision | lab.empty)[0]
    a0 = cands.array.astype(np.float64)
    poses = cam.camera_poses
    rng = np.random.default_rng(seed)
    n_free = min(len(free), per_frame - per_frame // 4)
    total = 0
    for fid in cam.frame_ids:
        pick = np.concatenate([rng.choice(free, n_free, replace=False),
                               rng.choice(other, min(len(other), per_frame - n_free), replace=False)])
        a = move_grasps(a0[pick], np.linalg.inv(poses[fid]) @ poses[0])
        a[:, 0] = rng.permutation(len(a)) / len(a) + 1e-3  # distinct confidences
        a[:, 16] = -1  # object ids are the evaluator's to assign
        path = dump / f"scene_{0:04d}" / camera / f"{fid:04d}.npy"
        path.parent.mkdir(parents=True, exist_ok=True)
        np.save(path, a.astype(np.float32))
        total += len(a)
    return total


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--side-python", help="python of the venv with graspnetAPI (else GTG_GRASPNETAPI_PYTHON)")
    ap.add_argument("--objects", type=int, default=4, help="objects in the synthesized scene")
    ap.add_argument("--frames", type=int, default=256, help="frames per camera (eval_scene reads 256)")
    ap.add_argument("--per-frame", type=int, default=8, help="grasps per frame in the dump")
    ap.add_argument("--camera", default="kinect")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--keep", type=Path, help="write root and dump here (kept) instead of a temporary folder")
    ap.add_argument("--json", type=Path, help="also write the figures as JSON here")
    args = ap.parse_args()
    py = side_python(args.side_python)
    if py is None:
        print("skipped: no side environment with graspnetAPI (give --side-python or GTG_GRASPNETAPI_PYTHON)")
        return 0
    with tempfile.TemporaryDirectory() as tmp:
        base = args.keep or Path(tmp)
        root, dump = base / "root", base / "dump"
        t0 = time.perf_counter()
        if not (root / "scenes" / "scene_0000").exists():
            synthesize(root, num_scenes=1, frames=args.frames, seed=args.seed, cameras=(args.camera,), noise=False,
                       config=SynthConfig(min_objects=args.objects, max_objects=args.objects))
        t_synth = time.perf_counter() - t0
        n = write_dump(root, dump, args.camera, args.per_frame, args.seed)
        print(f"synthesized 1 scene x {args.frames} frames in {t_synth:.0f} s; dump of {n} grasps", flush=True)

        out = base / "official.npz"
        t0 = time.perf_counter()
        proc = subprocess.run([py, str(SIDE), "eval-scene", str(root), args.camera, "0", str(dump), str(out)],
                              text=True, capture_output=True)
        t_off = time.perf_counter() - t0
        if proc.returncode != 0:
            print(proc.stdout[-2000:], proc.stderr[-4000:])
            print("official eval_scene failed")
            return 1
        print(proc.stdout.strip().splitlines()[-1])
        official = np.load(out)["acc"]

        ours_json = base / "ours.json"
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "gtg_data.cli.main", "evaluate", str(dump), "--root", str(root),
                        "--camera", args.camera, "--out", str(ours_json)], check=True, capture_output=True)
        t_ours = time.perf_counter() - t0
        frames = sorted(json.loads(ours_json.read_text())["frames"], key=lambda f: f["frame"])
        ours = np.stack([np.asarray(f["precision"]) for f in frames])
        if ours.shape != official.shape:
            print(f"shape mismatch: ours {ours.shape}, official {official.shape}")
            return 1
        diff = np.abs(ours - official)
        figures = {
            "frames": int(official.shape[0]), "grasps": n, "ap_official": 100 * float(official.mean()),
            "ap_ours": 100 * float(ours.mean()), "ap_abs_diff_points": 100 * abs(float(ours.mean() - official.mean())),
            "max_cell_diff": float(diff.max()), "frames_differing": int(np.sum(diff.max(axis=(1, 2)) > 1e-6)),  # evaluate --out rounds to 1e-8
            "official_s": round(t_off, 1), "ours_s": round(t_ours, 1),
        }
        print(f"eval_scene on a synthesized root: AP official {figures['ap_official']:.4f}, gtg-data evaluate "
              f"{figures['ap_ours']:.4f} (|diff| {figures['ap_abs_diff_points']:.2e} points, max cell diff "
              f"{figures['max_cell_diff']:.2e}, {figures['frames_differing']} of {figures['frames']} frames differ); "
              f"official {t_off:.0f} s, ours {t_ours:.0f} s")
        if args.json:
            args.json.write_text(json.dumps(figures, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
