"""`gtg-data predict` end to end by stage, on the real GraspNet example frame (1280x720 Kinect depth,
skipped without ../shared/data/graspnet_example) and on a synthesized frame (always: 8 primitives on a
table, ray cast at the example's intrinsics), with pipelines/graspnet-gtg2.toml and a 5-member ensemble.

Per frame: the CLI as a user runs it (a fresh interpreter: `python -m gtg_data.cli.main predict --depth ...
--timings`, wall time measured around the process, stages from --timings); the resident Predictor in this
process (the run loaded once; the third predict_depth call timed stage by stage, the stages plus
"(outside the stages)" adding up to the call's wall), with every member and with member 0 alone; and the
scoring of the same graphs in each form (plain Ensemble per member, fused, flat) and in the plan predict
takes. The ensemble is a real `gtg-data train` run (1 epoch on random graphs: the weights do not change the
work done). Targets (real frame, 2 cores): warm <= 3.5 s with 5 members, <= 1.2 s with 1; CLI wall <= warm + 2 s.

Usage: python benchmarks/bench_predict.py [--members 5] [--json out/bench/predict.json]
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "benchmarks"))

STAGES = ("start-up", "imports", "load model", "read inputs", "cloud + normals", "gpg", "inpaint", "nms", "scene cloud",
          "graphs", "scoring", "write dump + plot",
          "(outside the stages)")
WARM_STAGES = ("cloud + normals", "gpg", "inpaint", "nms", "scene cloud", "graphs", "scoring", "(outside the stages)")
FRAME_KEYS = ("cli_wall_s", "candidates", "scoring_plain_s", "scoring_fused_s", "scoring_flat_s", "scoring_predict_s",
              "scoring_predict_form", "warm_s", "warm_1_member_s", "cli_minus_warm_s",
              *(re.sub(r"\W+", "_", s).strip("_") + "_s" for s in STAGES),
              *("warm_" + re.sub(r"\W+", "_", s).strip("_") + "_s" for s in WARM_STAGES))
KEYS = ("members", *(f"{f}_{k}" for f in ("real", "synth") for k in FRAME_KEYS))


def _key(stage: str) -> str:
    return re.sub(r"\W+", "_", stage).strip("_") + "_s"


def make_run(folder: Path, members: int) -> Path:
    """A real training run folder (ensemble.json + best checkpoints) of `members` default-size GtGNets."""
    from gtg_data.loader import LoaderConfig
    from gtg_data.testing.graphs import random_store
    from gtg_data.train import TrainConfig, train_ensemble

    store = random_store(400, seed=0, n_scenes=5, frames_per_scene=1, feasible=0.3, min_nodes=20, max_nodes=40)
    cfg = TrainConfig(epochs=1, ensemble=members, device="cpu", plot_every=100,
                      loader=LoaderConfig(batch_size=64, num_collision=100, num_low_quality=100, block_graphs=64))
    train_ensemble(store, folder, config=cfg, show_progress=False)
    return folder


def real_frame(example: Path):
    """(uint16 depth, K, mask, factor_depth) of the graspnet-baseline example frame."""
    import cv2
    import scipy.io

    meta = scipy.io.loadmat(example / "meta.mat")
    K = np.asarray(meta["intrinsic_matrix"], np.float64)
    factor = float(np.asarray(meta["factor_depth"]).ravel()[0])
    depth = cv2.imread(str(example / "depth.png"), cv2.IMREAD_UNCHANGED)
    mask = cv2.imread(str(example / "workspace_mask.png"), cv2.IMREAD_UNCHANGED) > 0
    return depth, K, mask, factor


def synth_frame():
    """(uint16 depth, K, mask, 1000): 8 primitives on a table at the example's intrinsics (bench_candidates)."""
    from bench_candidates import H, K, W, scene_meshes

    from gtg_data.candidates.raycast import render_depth

    depth = render_depth(scene_meshes(), K, H, W)
    raw = np.where(np.isfinite(depth), np.round(depth * 1000), 0).astype(np.uint16)
    return raw, K, np.ones((H, W), bool), 1000.0


def run_cli(run: Path, frame, work: Path) -> tuple[float, dict, int]:
    """Wall seconds of the predict CLI in a fresh interpreter, its --timings stages and the grasp count."""
    import cv2

    depth, K, mask, factor = frame
    cv2.imwrite(str(work / "depth.png"), depth)
    cv2.imwrite(str(work / "mask.png"), mask.astype(np.uint8) * 255)
    np.save(work / "K.npy", K)
    cmd = [sys.executable, "-m", "gtg_data.cli.main", "predict", "--model", str(run), "--dump", str(work / "dump"),
           "--depth", str(work / "depth.png"), "--intrinsics", str(work / "K.npy"), "--mask", str(work / "mask.png"),
           "--factor-depth", str(factor), "--recipe", str(REPO / "pipelines" / "graspnet-gtg2.toml"),
           "--camera", "kinect", "--device", "cpu", "--plot-top", "0", "--timings"]
    env = {**os.environ, "PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    t0 = time.perf_counter()
    res = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=str(REPO))
    wall = time.perf_counter() - t0
    if res.returncode != 0:
        raise RuntimeError(f"predict failed ({res.returncode}): {res.stderr[-2000:]}")
    stages = {}
    for line in res.stderr.splitlines():
        for s in STAGES:
            if line.startswith(s + " ") and len(line.split()) >= 2:
                stages[s] = float(line[len(s):].split()[0])
    n = int(np.load(work / "dump" / "scene_0000" / "kinect" / "0000.npy").shape[0])
    return wall, stages, n


def warm_frame(run: Path, frame, members=None, calls: int = 3) -> tuple[float, dict]:
    """Wall seconds and stages of the `calls`-th predict_depth of a resident Predictor (run loaded once)."""
    from gtg_data.predict import Predictor
    from gtg_data.timing import StageTimer

    depth, K, mask, factor = frame
    predictor = Predictor(run, members=members, device="cpu", recipe=REPO / "pipelines" / "graspnet-gtg2.toml")
    d = depth.astype(np.float32) / factor
    for _ in range(calls):
        timer = StageTimer()
        t0 = time.perf_counter()
        predictor.predict_depth(d, K, mask, timer=timer)
        wall = time.perf_counter() - t0
    stages = dict(timer.seconds)
    stages["(outside the stages)"] = max(0.0, wall - sum(stages.values()))
    return wall, stages


def score_inprocess(run: Path, frame, reps: int = 2) -> tuple[dict, str, int]:
    """Seconds scoring the frame's graphs in each form and in predict's plan, best of reps, after a warm-up."""
    from gtg_data.candidates import dual_cloud_candidates
    from gtg_data.geometry import backproject, voxel_downsample_mean
    from gtg_data.graphs import build_graphs
    from gtg_data.model.scorer import FORMS, GraphScorer, ScoringPlan
    from gtg_data.pipeline import load_recipe
    from gtg_data.train import load_trained_ensemble

    depth, K, mask, factor = frame
    pcfg = load_recipe(REPO / "pipelines" / "graspnet-gtg2.toml")
    d = depth.astype(np.float32) / factor
    cands = dual_cloud_candidates(d, K, mask, config=pcfg.candidates, seed=0)
    pts, _ = backproject(d, K, mask)
    pts = voxel_downsample_mean(pts, float(pcfg.load.cloud_voxel_size))
    csr = build_graphs(pts, cands.grasps, config=pcfg.graph)
    from gtg_data.predict import Predictor

    ens = load_trained_ensemble(run)
    # the plan predict takes: the Predictor's own scorer (the run's scoring export, the cached plan; no torch)
    predict_scorer = Predictor(run, device="cpu", recipe=REPO / "pipelines" / "graspnet-gtg2.toml").scorer
    scorers = {form: GraphScorer(ens, device="cpu", plan=ScoringPlan(form=form, batch_size=32 if form == "flat" else 64))
               for form in FORMS}
    scorers["predict"] = predict_scorer
    out = {}
    for name, sc in scorers.items():
        sc.score(csr)
        best = float("inf")
        for _ in range(reps):
            t0 = time.perf_counter()
            sc.score(csr)
            best = min(best, time.perf_counter() - t0)
        out[name] = best
    plan = predict_scorer.plan
    return out, f"{plan.form}:{plan.batch_size}", csr.num_graphs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--members", type=int, default=5)
    ap.add_argument("--example", type=Path, default=REPO.parent / "shared" / "data" / "graspnet_example",
                    help="the GraspNet example frame folder (default ../shared/data/graspnet_example)")
    from benchjson import add_json_arg, write_json

    add_json_arg(ap)
    args = ap.parse_args()
    print(f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f} (figures taken under this load)")
    fig = {"members": args.members}
    with tempfile.TemporaryDirectory(prefix="gtg-bench-predict-") as tmp:
        tmp = Path(tmp)
        run = make_run(tmp / "run", args.members)
        frames = {"synth": synth_frame}
        if (args.example / "depth.png").is_file():
            frames = {"real": lambda: real_frame(args.example), **frames}
        else:
            print(f"real frame skipped: {args.example} not present")
        for name, load in frames.items():
            frame = load()
            work = tmp / name
            work.mkdir()
            # the resident runs first: their Predictor records the scoring plan (a first use on this machine
            # measures it), so the CLI below times a user's usual run, not the one-off measurement
            warm, warm_stages = warm_frame(run, frame)
            warm_1, _ = warm_frame(run, frame, members=[0])
            wall, stages, n = run_cli(run, frame, work)
            times, plan, n_graphs = score_inprocess(run, frame)
            fig.update({f"{name}_cli_wall_s": wall, f"{name}_candidates": n, f"{name}_warm_s": warm,
                        f"{name}_warm_1_member_s": warm_1, f"{name}_cli_minus_warm_s": wall - warm,
                        f"{name}_scoring_predict_form": plan})
            fig.update({f"{name}_scoring_{form}_s": t for form, t in times.items()})
            fig.update({f"{name}_{_key(s)}": v for s, v in stages.items()})
            fig.update({f"{name}_warm_{_key(s)}": v for s, v in warm_stages.items()})
            print(f"{name} frame: {n} candidates, `gtg-data predict` wall {wall:.2f} s (target <= warm + 2 s), "
                  f"resident Predictor, third call: {warm:.2f} s with {args.members} members (target <= 3.5 s), "
                  f"{warm_1:.2f} s with 1 (target <= 1.2 s)")
            print(f"  {'stage':<22} {'CLI':>8} {'warm':>8}")
            for s in STAGES:
                if s in stages or s in warm_stages:
                    cli = f"{stages[s]:8.3f}" if s in stages else f"{'':8}"
                    w = f"{warm_stages[s]:8.3f}" if s in warm_stages else f"{'':8}"
                    print(f"  {s:<22} {cli} {w}")
            print(f"  in-process scoring of the {n_graphs} graphs: " + ", ".join(
                f"{form} {t:.3f} s" for form, t in times.items()) + f" (predict's plan: {plan})")
    write_json(args.json, "predict", fig, KEYS)


if __name__ == "__main__":
    main()
