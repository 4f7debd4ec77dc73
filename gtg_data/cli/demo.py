"""`gtg-data demo --out DIR` (`make demo`): synthesize scenes, build the graph store, print its summary."""

from __future__ import annotations

import importlib.util
import shutil
from pathlib import Path

from gtg_data.cameras import CAMERAS


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "demo",
        help="the main job end to end on synthetic data: synthesize -> build store -> summary",
        description=(
            "Runs the demo recipe (pipelines/demo.toml; an installed package ships it as gtg_data/recipes/demo.toml): "
            "synthesizes a few GraspNet-layout scenes into DIR/graspnet, builds the relabelled graph store "
            "DIR/store.zarr with dask, prints the `gtg-data info` summary and writes DIR/score_histogram.png; "
            "then (unless --no-train) trains a tiny 2-model ensemble for 3 epochs (DIR/model), predicts grasps "
            "for the demo frames (DIR/dump) and evaluates them with the GraspNet AP protocol "
            "(DIR/eval_<camera>.json). Rerunning reuses what is already there."
        ),
    )
    p.add_argument("--out", required=True, help="output folder (created)")
    p.add_argument("--scenes", type=int, help="number of synthetic scenes (default: the recipe's, 3)")
    p.add_argument("--cameras", help="cameras, e.g. kinect or kinect,realsense (default: both)")
    p.add_argument("--workers", type=int, help="LocalCluster worker processes (0 = CPU cores)")
    p.add_argument("--scheduler", help="address of an existing dask scheduler (default: a LocalCluster)")
    p.add_argument("--force", action="store_true",
                   help="rebuild every unit of the store, and retrain (DIR/model and DIR/dump are replaced)")
    p.add_argument("--no-train", action="store_true",
                   help="stop after the store (skip the tiny train -> predict -> evaluate step)")
    p.add_argument("--eval-camera", choices=CAMERAS, default="kinect",
                   help="camera predicted and evaluated after training (default kinect)")
    p.set_defaults(func=run)


def run(args) -> int:
    from gtg_data.pipeline import run_pipeline
    from gtg_data.pipeline.demo import demo_config
    from gtg_data.plots.histogram import plot_score_histogram
    from gtg_data.store import open_store
    from gtg_data.store.tools.summary import current_stats, format_summary

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cfg = demo_config(out, num_scenes=args.scenes, cameras=args.cameras, workers=args.workers,
                      scheduler=args.scheduler)
    summary = run_pipeline(cfg, force=args.force)
    print(summary.format())
    print()
    store = open_store(str(cfg.store))
    stats, from_file = current_stats(store)
    histogram = out / "score_histogram.png"
    plot_score_histogram(stats, histogram, title=f"Score distribution per camera: {cfg.store}")
    print(format_summary(store, stats, from_file, name=str(cfg.store)))
    print(f"histogram    {histogram}")
    if not summary.ok:
        return 1
    if args.no_train:
        return 0
    if not _train_available():
        print("train/predict/evaluate are not installed; stopping after the store")
        return 0
    if args.force:  # a rebuilt store needs a new model: the old training run could not be resumed on it
        for name in ("model", "dump"):
            if (out / name).is_dir():
                shutil.rmtree(out / name)
    from gtg_data.demo import DemoTrainConfig, train_predict_evaluate
    from gtg_data.evaluation import format_results

    tc = DemoTrainConfig(camera=args.eval_camera)
    print(f"\n== demo: train {tc.ensemble} models x {tc.epochs} epochs -> predict {tc.camera} -> evaluate")
    res = train_predict_evaluate(cfg, out, config=tc)
    members = ", ".join(f"member {m['index']}: best val MSE {_num(m['best_val_mse'])} (epoch {m['best_epoch']})"
                        for m in res["train"]["members"])
    print(f"model        {out / 'model'} ({members})")
    print(f"dump         {out / 'dump'} ({len(res['predict'])} frames)")
    print(format_results(res["evaluate"]))
    print(f"wrote {out / f'eval_{tc.camera}.json'}")
    return 0


def _num(v) -> str:
    return "-" if v is None else f"{v:.4f}"


def _train_available() -> bool:
    return all(importlib.util.find_spec(f"gtg_data.{m}") is not None for m in ("train", "predict", "evaluation"))
