"""`gtg-data demo --out DIR` (`make demo`): synthesize scenes, build the graph store, print its summary."""

from __future__ import annotations

import importlib.util
from pathlib import Path


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "demo",
        help="the main job end to end on synthetic data: synthesize -> build store -> summary",
        description=(
            "Runs the demo recipe (pipelines/demo.toml, or its embedded copy in an installed package): "
            "synthesizes a few GraspNet-layout scenes into DIR/graspnet, builds the relabelled graph store "
            "DIR/store.zarr with dask, prints the `gtg-data info` summary and writes DIR/score_histogram.png. "
            "Rerunning reuses what is already there."
        ),
    )
    p.add_argument("--out", required=True, help="output folder (created)")
    p.add_argument("--scenes", type=int, help="number of synthetic scenes (default: the recipe's, 3)")
    p.add_argument("--cameras", help="cameras, e.g. kinect or kinect,realsense (default: both)")
    p.add_argument("--workers", type=int, help="LocalCluster worker processes (0 = CPU cores)")
    p.add_argument("--scheduler", help="address of an existing dask scheduler (default: a LocalCluster)")
    p.add_argument("--force", action="store_true", help="rebuild every unit of the store")
    p.add_argument("--no-train", action="store_true",
                   help="stop after the store (skip the tiny train -> predict -> evaluate step when available)")
    p.set_defaults(func=run)


def run(args) -> int:
    from gtg_data.cli.main import main as cli_main
    from gtg_data.pipeline import run_pipeline
    from gtg_data.pipeline.demo import demo_config

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cfg = demo_config(out, num_scenes=args.scenes, cameras=args.cameras, workers=args.workers,
                      scheduler=args.scheduler)
    summary = run_pipeline(cfg, force=args.force)
    print(summary.format())
    print()
    rc = cli_main(["info", str(cfg.store), "--histogram", str(out / "score_histogram.png")])
    if not summary.ok:
        return 1
    if rc:
        return rc
    if not args.no_train and _train_available():
        from gtg_data.pipeline.demo import train_predict_evaluate

        return train_predict_evaluate(cfg, out)
    return 0


def _train_available() -> bool:
    return all(importlib.util.find_spec(f"gtg_data.cli.{m}") is not None for m in ("train", "predict", "evaluate"))
