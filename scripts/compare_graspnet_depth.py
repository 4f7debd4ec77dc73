"""Label histogram of GPG candidates under both GraspNet depth conventions (gpg.md §9).

GPG places the fingertips at `top`; the GraspNet translation is t = top - depth * approach. With
depth = 0.02 the evaluator's palm lies 2 cm inside GPG's closing region, with depth = 0.04 it coincides
with GPG's hand base. This script synthesizes a few scenes (or reads --root), runs the dual-cloud GPG once
per frame, re-expresses the same candidates with each depth, relabels them with the evaluator's gripper
and prints the class shares. It is the measurement behind the default `GPGConfig.graspnet_depth = 0.04`.

    python scripts/compare_graspnet_depth.py --scenes 2 --samples 300
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
from pathlib import Path

import numpy as np

from gtg_data.candidates import DualCloudConfig, GPGConfig, dual_cloud_candidates
from gtg_data.grasp import GraspArray
from gtg_data.graspnet import GraspNetRoot
from gtg_data.label_classes import CLASS_NAMES
from gtg_data.labels import LabelConfig, SceneModel, relabel
from gtg_data.synth import synthesize


def with_depth(grasps: GraspArray, depth_from: float, depth_to: float) -> GraspArray:
    """The same physical grasps (same fingertip position) written with another GraspNet depth."""
    a = grasps.array.copy()
    approach = grasps.approaches.astype(np.float64)
    a[:, 13:16] = grasps.translations + (depth_from - depth_to) * approach
    a[:, 3] = depth_to
    return GraspArray(a)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--root", type=Path, help="an existing GraspNet root (default: synthesize one)")
    ap.add_argument("--scenes", type=int, default=2)
    ap.add_argument("--camera", default="kinect")
    ap.add_argument("--samples", type=int, default=300, help="GPG samples per cloud")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    tmp = None
    root_path = args.root
    if root_path is None:
        tmp = tempfile.TemporaryDirectory()
        root_path = Path(tmp.name) / "root"
        synthesize(root_path, num_scenes=args.scenes, frames=1, seed=args.seed, cameras=(args.camera,), noise=True)
    root = GraspNetRoot(root_path)
    base_depth = GPGConfig().graspnet_depth
    cfg = DualCloudConfig(gpg=dataclasses.replace(GPGConfig(), num_samples=args.samples))
    counts = {0.02: np.zeros(3, int), 0.04: np.zeros(3, int)}
    for sid in root.scene_ids[: args.scenes]:
        frame = root.scene(sid).camera(args.camera).frame(0)
        cands = dual_cloud_candidates(frame.depth, frame.intrinsics, frame.workspace_mask, config=cfg, seed=args.seed)
        scene = SceneModel.from_frame(frame, root)
        for depth in counts:
            labels = relabel(with_depth(cands.grasps, base_depth, depth), scene, LabelConfig())
            counts[depth] += np.bincount(labels.cls.astype(int), minlength=3)
    print(f"GPG candidates relabelled with the evaluator's gripper ({args.scenes} scenes, {args.camera})")
    print(f"{'depth':>6} " + " ".join(f"{CLASS_NAMES[c]:>12}" for c in range(3)) + f" {'total':>7}")
    for depth, c in counts.items():
        share = c / max(c.sum(), 1)
        print(f"{depth:>6.2f} " + " ".join(f"{100 * s:>11.1f}%" for s in share) + f" {c.sum():>7d}")
    if tmp is not None:
        tmp.cleanup()


if __name__ == "__main__":
    main()
