"""`gtg-data cell`: a simulated 4-DoF clearing session (Kinect v1 + Delta robot), logged to MCAP."""

from __future__ import annotations

import argparse
import re


def _objects(text: str) -> tuple[int, int]:
    m = re.fullmatch(r"\s*(\d+)\s*(?:-\s*(\d+))?\s*", text)
    if not m:
        raise argparse.ArgumentTypeError(f"--objects must be N or MIN-MAX (e.g. 5-8), got {text!r}")
    lo = int(m.group(1))
    hi = int(m.group(2) or lo)
    if not 1 <= lo <= hi:
        raise argparse.ArgumentTypeError(f"--objects needs 1 <= MIN <= MAX, got {text!r}")
    return lo, hi


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "cell", help="run a simulated 4-DoF grasping session (Kinect v1 + Delta robot) logged to MCAP",
        description="Clearing session of the paper's real-world pipeline, simulated: per scene a random 5-8 "
                    "object subset is placed; capture (simulated Kinect v1) -> cloud (base frame, kNN denoise, "
                    "2 mm voxels) -> 4-DoF heuristic candidates -> scores -> best IK-feasible grasp -> Delta "
                    "execution -> outcome by the relabeller's physics on the true meshes (--judge analytic) or by a MuJoCo "
                    "execution (--judge physics); repeated until the "
                    "table is clear or the attempt limit. Writes OUT/session.mcap, OUT/attempts.parquet, "
                    "OUT/table.txt and prints table:robotics_experiments.")
    p.add_argument("--scenes", type=int, default=5, help="number of scenes (default 5, as the paper)")
    p.add_argument("--seed", type=int, default=0, help="seed of scene layout and sensor noise (default 0)")
    p.add_argument("--objects", type=_objects, default=(5, 8), help="objects per scene, N or MIN-MAX (default 5-8)")
    p.add_argument("--ensemble", default=None, help="folder of GtG 2.0 ensemble checkpoints (*.pt): the real scorer")
    p.add_argument("--scorer", choices=("auto", "ensemble", "heuristic"), default="auto",
                   help="auto: the ensemble when --ensemble is given, else the heuristic fallback")
    p.add_argument("--out", default="cell_session", help="output folder (default ./cell_session)")
    p.add_argument("--max-attempts", type=int, default=None, help="attempt limit per scene (default 2 x objects)")
    p.add_argument("--gripper", default="evaluator", help="gripper model of the outcome physics (default evaluator)")
    p.add_argument("--calibration", default=None,
                   help="TOML/JSON with the 4x4 'camera_to_base' of the Kinect (default: the built-in cell layout)")
    p.add_argument("--judge", choices=("analytic", "physics"), default="analytic",
                   help="outcome of an execution: analytic = the relabeller's force closure on the true meshes "
                        "(the labels' own physics); physics = MuJoCo execution (gtg_data.sim, docs/physics.md): "
                        "lifted objects leave, the others settle, the next capture shows the new scene")
    p.add_argument("--friction", type=float, default=None, help="with --judge physics: friction (default 0.8)")
    p.add_argument("--decomposition", choices=("coacd", "hull"), default="coacd",
                   help="with --judge physics: non-convex objects as CoACD parts (cached) or convex hulls")
    p.add_argument("--image-scale", type=float, default=1.0, help="scale the 640x480 Kinect image (e.g. 0.5 for speed)")
    p.set_defaults(func=run)


def run(args) -> int:
    from gtg_data.cell import CellConfig, format_table, make_scorer, run_cell
    from gtg_data.cell.scoring import HeuristicConfig
    from gtg_data.config import override

    if args.max_attempts is not None and args.max_attempts < 1:
        raise ValueError(f"--max-attempts must be >= 1, got {args.max_attempts}")
    if not 0.1 <= args.image_scale <= 1.0:
        raise ValueError(f"--image-scale must be in [0.1, 1], got {args.image_scale}")
    camera_to_base = None
    if args.calibration:
        from gtg_data.capture import load_calibration

        camera_to_base = tuple(load_calibration(args.calibration).camera_to_base.ravel().tolist())
    config = override(CellConfig(), {"gripper": args.gripper, "max_attempts": args.max_attempts,
                                     "scene.camera_to_base": camera_to_base, "judge": args.judge,
                                     "scene.min_objects": args.objects[0], "scene.max_objects": args.objects[1],
                                     "physics.friction": args.friction,
                                     "physics.sim.decomp.method": args.decomposition})
    if args.image_scale != 1.0:
        config = override(config, {"camera": config.camera.scaled(args.image_scale)})
    scorer = make_scorer(args.scorer, args.ensemble, HeuristicConfig(gripper=args.gripper))
    report = run_cell(args.out, num_scenes=args.scenes, seed=args.seed, scorer=scorer,
                      config=config)
    print(format_table(report.scenes))
    print(f"scorer: {report.scorer}; judge: {args.judge}; session log: {report.mcap_path}")
    return 0
