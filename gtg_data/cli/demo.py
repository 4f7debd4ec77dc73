"""`gtg-data demo --out DIR` (`make demo`): synthesize scenes, build the graph store, print its summary."""

from __future__ import annotations

import importlib.util
import shutil
from dataclasses import dataclass
from pathlib import Path

from gtg_data.cameras import CAMERAS


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "demo",
        help="the main job end to end on synthetic data: synthesize -> build store -> summary",
        description=(
            "Runs the demo recipe (pipelines/demo.toml, or its embedded copy in an installed package): "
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
    if args.no_train:
        return 0
    if not _train_available():
        print("train/predict/evaluate commands are not installed; stopping after the store")
        return 0
    if args.force:  # a rebuilt store needs a new model: the old training run could not be resumed on it
        for name in ("model", "dump"):
            if (out / name).is_dir():
                shutil.rmtree(out / name)
    return train_predict_evaluate(cfg, out, DemoTrainConfig(camera=args.eval_camera))


@dataclass(frozen=True)
class DemoTrainConfig:
    """The demo's tiny training -> prediction -> evaluation (seconds, not the paper's hours)."""

    epochs: int = 3  # demo: 3 epochs per model (paper: 500)
    ensemble: int = 2  # demo: 2 models (paper: 5)
    batch_size: int = 64  # graphs per batch (paper: 256; smaller for the tiny store)
    num_collision: int = 150  # collision graphs per epoch set (the demo store has ~550)
    num_low_quality: int = 40  # low-quality graphs per epoch set (the demo store has ~120)
    camera: str = "kinect"  # camera predicted and evaluated
    seed: int = 0


def _train_available() -> bool:
    return all(importlib.util.find_spec(f"gtg_data.cli.{m}") is not None for m in ("train", "predict", "evaluate"))


def train_predict_evaluate(cfg, out: Path, tc: DemoTrainConfig = DemoTrainConfig()) -> int:
    """`gtg-data train` on the demo store -> `gtg-data predict` on its frames -> `gtg-data evaluate` (AP)."""
    from gtg_data.cli.main import main as cli_main

    scenes = ",".join(str(s) for s in cfg.load.scenes)
    frames = ",".join(str(f) for f in cfg.load.frames)
    model, dump = out / "model", out / "dump"
    steps = [
        ("train", ["train", str(cfg.store), "--out", str(model), "--epochs", str(tc.epochs), "--ensemble",
                   str(tc.ensemble), "--batch-size", str(tc.batch_size), "--num-collision", str(tc.num_collision),
                   "--num-low-quality", str(tc.num_low_quality), "--seed", str(tc.seed)]
         + (["--resume"] if (model / "ensemble.json").exists() else [])),
        ("predict", ["predict", "--model", str(model), "--dump", str(dump), "--root", str(cfg.root), "--camera",
                     tc.camera, "--scenes", scenes, "--frames", frames, "--plot-top", "0", "--seed", str(tc.seed)]),
        ("evaluate", ["evaluate", str(dump), "--root", str(cfg.root), "--camera", tc.camera, "--scenes", scenes,
                      "--frames", frames, "--out", str(out / f"eval_{tc.camera}.json")]),
    ]
    for name, argv in steps:
        print(f"\n== demo: gtg-data {' '.join(argv)}")
        rc = cli_main(argv)
        if rc:
            print(f"demo: `gtg-data {name}` failed with exit status {rc}")
            return rc
    return 0
