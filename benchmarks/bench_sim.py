"""Benchmark: physics trials per second per core on a 10-object synthesized scene (target >= 20).

The scene is written by gtg_data.synth (10 procedural objects, CoACD parts cached in --cache-dir); its
candidates come from the pipeline's dual-cloud GPG stage and are labelled by the relabeller; N grasps per
label class (feasible spread over score bins) are simulated at four frictions in this one process.
Baseline in the same process, on a subset: the plain approach of compiling a fresh MuJoCo model per trial
without sleeping bodies (gtg_data.sim compiles once per scene, restores a settled snapshot per friction and
lets resting objects sleep). Outcomes of the two are compared.
Usage: python benchmarks/bench_sim.py [--sample 10] [--baseline 12] [--cache-dir DIR]
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from gtg_data.graspnet import GraspNetRoot
from gtg_data.pipeline.config import PipelineConfig
from gtg_data.pipeline.stages import make_candidates, make_labels
from gtg_data.sim import SimConfig, SimWorld, frame_bodies, grasps_to_world, run_trial
from gtg_data.sim.config import DecompConfig
from gtg_data.sim.sampling import sample_per_class
from gtg_data.synth import SynthConfig, synthesize

EDGES = (0.0, 0.25, 0.5, 0.75, 1.0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sample", type=int, default=10, help="grasps per label class")
    ap.add_argument("--baseline", type=int, default=12, help="trials of the per-trial-compile baseline")
    ap.add_argument("--cache-dir", default=None, help="CoACD cache (default: the user cache)")
    ap.add_argument("--root", default=None, help="reuse a synthesized root (scene 0 with 10 objects)")
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from benchjson import add_json_arg, write_json

    add_json_arg(ap)
    a = ap.parse_args()
    cfg = SimConfig(decomp=DecompConfig(cache_dir=a.cache_dir))
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(a.root) if a.root else Path(tmp)
        if not a.root:
            synthesize(path, num_scenes=1, frames=1, seed=0, cameras=("kinect",), noise=False,
                       config=SynthConfig(min_objects=10, max_objects=10))
        root = GraspNetRoot(path)
        frame = root.scene(0).camera("kinect").frame(0)
        t = time.perf_counter()
        bodies = frame_bodies(frame, root, config=cfg)
        t_decomp = time.perf_counter() - t
        pcfg = PipelineConfig()
        cands = make_candidates(frame, pcfg, 0)
        labels = make_labels(cands.grasps, frame, str(path), pcfg)
        idx = sample_per_class(labels.cls, labels.score, n=a.sample, edges=EDGES, rng=np.random.default_rng(0))
        g = grasps_to_world(cands.grasps[idx], frame)
        t = time.perf_counter()
        world = SimWorld(bodies, np.eye(4), hand=cfg.hand, world=cfg.world)
        t_compile = time.perf_counter() - t
        jobs = [(j, mu) for mu in cfg.frictions for j in range(len(idx))]
        results = {}
        c0, t0 = time.process_time(), time.perf_counter()
        for j, mu in jobs:
            results[(j, mu)] = run_trial(world, g.rotations[j], g.translations[j], width=g.widths[j],
                                         depth=g.depths[j], target_id=int(labels.object_id[idx[j]]), friction=mu,
                                         config=cfg.trial)
        cpu, wall = time.process_time() - c0, time.perf_counter() - t0
        n = len(jobs)
        outcomes = {}
        for r in results.values():
            outcomes[r.outcome] = outcomes.get(r.outcome, 0) + 1
        print(f"scene: {len(bodies)} objects, {sum(len(b.parts) for b in bodies)} convex parts "
              f"(decomposition/cache {t_decomp:.1f} s, compile {t_compile:.2f} s); {len(cands)} candidates")
        print(f"gtg_data.sim: {n} trials in {wall:.1f} s wall / {cpu:.1f} s CPU = {n / cpu:.1f} trials/s per core "
              f"(CPU time; {n / wall:.1f}/s wall); outcomes {outcomes}")
        # baseline: a fresh model per trial, no sleeping bodies
        plain = SimConfig(world=dataclasses.replace(cfg.world, sleep=False))
        sub = jobs[:: max(1, len(jobs) // max(1, a.baseline))][: a.baseline]
        same = 0
        c0 = time.process_time()
        for j, mu in sub:
            w = SimWorld(bodies, np.eye(4), hand=plain.hand, world=plain.world)
            r = run_trial(w, g.rotations[j], g.translations[j], width=g.widths[j], depth=g.depths[j],
                          target_id=int(labels.object_id[idx[j]]), friction=mu, config=plain.trial)
            same += r.success == results[(j, mu)].success
        bcpu = time.process_time() - c0
        print(f"baseline (compile per trial, no sleep): {len(sub)} trials in {bcpu:.1f} s CPU = "
              f"{len(sub) / bcpu:.1f} trials/s per core; speed-up {len(sub) / bcpu and (n / cpu) / (len(sub) / bcpu):.1f}x; "
              f"same success verdict on {same}/{len(sub)}")
        write_json(a.json, "sim", {"trials": n, "trials_s_per_core": n / cpu, "baseline_trials_s_per_core":
                                   len(sub) / bcpu, "speedup": (n / cpu) / (len(sub) / bcpu) if bcpu else None,
                                   "same_verdict": same, "baseline_trials": len(sub)},
                   ("trials", "trials_s_per_core", "baseline_trials_s_per_core", "speedup", "same_verdict",
                    "baseline_trials"))


if __name__ == "__main__":
    main()
