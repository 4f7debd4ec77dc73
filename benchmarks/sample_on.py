"""Where GPG samples: [candidates.gpg] sample_on = "cloud" (paper sub:m1) vs "objects", on synthesized scenes.

Per setting, over every frame of the scenes: candidates per frame, share of candidates on objects (the point
2 cm along the approach from the grasp centre projects onto an object pixel of the label image), share
feasible under the evaluator's physics (gtg_data.labels, class 2), and, with --model RUN (a `gtg-data
train` run folder), the AP of that ensemble's predictions with the setting's candidates (GraspNet protocol).

  python benchmarks/sample_on.py --root out/ablation/root --scenes 8-9 --model out/ablation/seed_0/ensemble
  python benchmarks/sample_on.py --out /tmp/so --scenes 0-1        # synthesizes 2 scenes first

Synthetic-data figures. Timings are not the point here; the machine load does not change the shares.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np


def shares(root: Path, scenes, frames, cfg, camera: str, seed: int) -> dict:
    from gtg_data.candidates.plot import project
    from gtg_data.graspnet import GraspNetRoot
    from gtg_data.pipeline import stages

    g = GraspNetRoot(root)
    n, on_obj, feas, per_frame = 0, 0, 0, []
    for s in scenes:
        for f in frames:
            fr = g.scene(s).camera(camera).frame(f)
            cs = stages.make_candidates(fr, cfg, seed + 1000 * s + f)
            if len(cs) == 0:
                per_frame.append(0)
                continue
            lab = stages.make_labels(cs.grasps, fr, str(root), cfg)
            t = cs.grasps.translations + 0.02 * cs.grasps.rotations[:, :, 0]
            px = np.rint(project(t, fr.intrinsics)).astype(np.int64)
            H, W = fr.label.shape
            ok = (px[:, 0] >= 0) & (px[:, 0] < W) & (px[:, 1] >= 0) & (px[:, 1] < H)
            obj = np.zeros(len(cs), bool)
            obj[ok] = fr.label[px[ok, 1], px[ok, 0]] > 0
            n += len(cs)
            on_obj += int(obj.sum())
            feas += int((lab.cls == 2).sum())
            per_frame.append(len(cs))
    return {"candidates": n, "per_frame_mean": float(np.mean(per_frame)) if per_frame else 0.0,
            "on_objects": on_obj / max(n, 1), "feasible": feas / max(n, 1)}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--root", type=Path, help="synthesized GraspNet root (default: synthesize into --out/root)")
    p.add_argument("--out", type=Path, default=Path("out/sample_on"))
    p.add_argument("--scenes", default="0-1")
    p.add_argument("--frames", default="0")
    p.add_argument("--camera", default="realsense")
    p.add_argument("--samples", type=int, default=300, help="GPG samples per cloud (default 300)")
    p.add_argument("--model", type=Path, help="trained run folder: also the AP of its predictions per setting")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)

    from gtg_data.ids import parse_ids
    from gtg_data.pipeline import PipelineConfig

    scenes, frames = list(parse_ids(args.scenes, "--scenes")), list(parse_ids(args.frames, "--frames"))
    root = args.root
    args.out.mkdir(parents=True, exist_ok=True)
    if root is None:
        from gtg_data.synth import synthesize

        root = args.out / "root"
        if not (root / "scenes" / f"scene_{max(scenes):04d}").is_dir():
            synthesize(root, num_scenes=max(scenes) + 1, frames=max(frames) + 1, seed=args.seed,
                       cameras=(args.camera,))
    base = PipelineConfig()
    result = {}
    for setting in ("cloud", "objects"):
        gpg = dataclasses.replace(base.candidates.gpg, num_samples=args.samples, sample_on=setting)
        cfg = dataclasses.replace(base, candidates=dataclasses.replace(base.candidates, gpg=gpg))
        r = shares(root, scenes, frames, cfg, args.camera, args.seed)
        if args.model:
            from gtg_data.evaluation import evaluate_dump
            from gtg_data.predict import PredictConfig, predict_frames, resolve_pipeline_config
            from gtg_data.train import load_trained_ensemble, read_ensemble_json, resolve_device

            ensemble_json = read_ensemble_json(args.model)
            pcfg = resolve_pipeline_config(None, ensemble_json=ensemble_json)
            pcfg = dataclasses.replace(pcfg, candidates=dataclasses.replace(
                pcfg.candidates, gpg=dataclasses.replace(pcfg.candidates.gpg, num_samples=args.samples,
                                                         sample_on=setting)))
            ens = load_trained_ensemble(args.model, map_location=resolve_device("cpu"))
            dump = args.out / f"dump_{setting}"
            predict_frames(root, scenes, args.camera, frames=frames, ensemble=ens, pipeline_config=pcfg, dump=dump,
                           config=PredictConfig(plot_top=0))
            ev = evaluate_dump(dump, root, camera=args.camera, scenes=scenes, frames=frames)["overall"]
            r.update({"ap": 100 * ev["ap"], "ap_0.8": 100 * ev["ap_0.8"], "ap_0.4": 100 * ev["ap_0.4"]})
        result[setting] = r
        print(setting, json.dumps(r), flush=True)
    doc = {"root": str(root), "scenes": scenes, "frames": frames, "camera": args.camera, "samples": args.samples,
           "model": str(args.model) if args.model else None, "results": result,
           "note": "synthetic scenes; on_objects = approach point 2 cm past the grasp centre on an object pixel"}
    (args.out / "sample_on.json").write_text(json.dumps(doc, indent=2))
    print("| sample_on | candidates/frame | on objects | feasible |" + (" AP | AP0.8 | AP0.4 |" if args.model else ""))
    for k, r in result.items():
        line = f"| {k} | {r['per_frame_mean']:.0f} | {r['on_objects']:.1%} | {r['feasible']:.1%} |"
        if args.model:
            line += f" {r['ap']:.2f} | {r['ap_0.8']:.2f} | {r['ap_0.4']:.2f} |"
        print(line)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
