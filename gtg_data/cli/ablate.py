"""`gtg-data ablate`: the inside-only / inside+outside / ensemble ablation (paper, tab:ablation_studies)."""

from __future__ import annotations

import argparse
from pathlib import Path

from gtg_data.cameras import CAMERA_HELP, CAMERAS

DESCRIPTION = """Ablation of the paper's tab:ablation_studies on a held-out split of a store and its GraspNet
root: trains (i) one model on inside points only, (ii)+(iii) an ensemble on inside + outside points (member 0
is the single model of (ii)) on the training scenes, predicts the held-out scenes' frames (ids divisible by
--frame-step) and scores each with the GraspNet AP protocol. Prints the table and writes DIR/ablation.json.
On a synthetic store these are synthetic-data figures, not GraspNet-1Billion results."""


def register(subparsers) -> None:
    p = subparsers.add_parser("ablate", help="inside-only vs inside+outside vs ensemble AP ablation",
                              description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("store", help="graph store built from --root")
    p.add_argument("--root", type=Path, required=True, help="GraspNet root the store was built from")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--camera", choices=CAMERAS, help=CAMERA_HELP)
    p.add_argument("--test-scenes", help="held-out scenes, e.g. '2' (default: the last 10 %% of the store's scenes)")
    p.add_argument("--frame-step", type=int, default=10, help="evaluate frames with id %% step == 0 (default 10)")
    p.add_argument("--epochs", type=int, help="epochs per model (default 500)")
    p.add_argument("--ensemble", type=int, help="ensemble size (default 5)")
    p.add_argument("--batch-size", type=int, help="graphs per batch (default 256)")
    p.add_argument("--hidden", type=int, help="hidden width (default 71)")
    p.add_argument("--device", choices=("auto", "cpu", "cuda"), default="auto",
                   help="where training and scoring run (auto: CUDA when present)")
    p.add_argument("--eval-workers", type=int, default=1, help="evaluation processes (default 1)")
    p.add_argument("--resume", action="store_true", help="continue interrupted training runs in --out")
    p.set_defaults(func=run)


def run(args) -> int:
    from gtg_data.ablate import AblationConfig, format_table, run_ablation
    from gtg_data.cameras import resolve_camera
    from gtg_data.config import override
    from gtg_data.ids import parse_ids
    from gtg_data.store import open_store
    from gtg_data.train import TrainConfig

    tc = override(TrainConfig(), {"device": args.device, "epochs": args.epochs, "ensemble": args.ensemble,
                                  "loader.batch_size": args.batch_size or None, "model.hidden": args.hidden or None})
    cfg = AblationConfig(camera=resolve_camera(args.camera, args.root), frame_step=args.frame_step, eval_workers=args.eval_workers,
                         test_scenes=parse_ids(args.test_scenes, "--test-scenes") if args.test_scenes else (), train=tc)
    result = run_ablation(open_store(args.store), args.root, args.out, config=cfg, resume=args.resume)
    print(format_table(result))
    return 0
