"""`gtg-data simulate`: physics check of the labels (MuJoCo lift trials per label class and friction)."""

from __future__ import annotations

from gtg_data.cli._help import DefaultsHelpFormatter
from gtg_data.cli._workers import add_fanout_flags, scheduler_of


def _floats(text: str, what: str) -> tuple[float, ...]:
    try:
        vals = tuple(float(x) for x in text.split(",") if x.strip())
    except ValueError as exc:
        raise ValueError(f"--{what}: expected comma-separated numbers, got {text!r}") from exc
    if not vals:
        raise ValueError(f"--{what}: no values in {text!r}")
    return vals


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "simulate", help="physics check of the labels: MuJoCo lift trials per label class and friction",
        description="Sample N grasps per label class (collision -1, low quality -0.5, feasible spread over score "
                    "bins) of every unit of a store (or generate and label candidates on a root's frames), "
                    "execute each with a simulated parallel-jaw hand (evaluator gripper dimensions, force-limited "
                    "fingers, free-floating wrist) at every friction: approach, close, lift 10 cm, hold. Writes "
                    "OUT/sim.parquet (one row per trial), OUT/summary.json (success per class and score bin with "
                    "95 % Wilson intervals, agreement with force closure) and OUT/calibration.png. Units run in "
                    "parallel with dask. See docs/physics.md.",
        formatter_class=DefaultsHelpFormatter)
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--store", help="a gtg-data store: its committed units, grasps and labels")
    src.add_argument("--root", help="a GraspNet root: candidates are generated and labelled per frame")
    p.add_argument("--model-root", default=None, help="GraspNet root of the models with --store "
                                                       "(default: the root recorded in the store)")
    p.add_argument("--units", default=None, help="comma-separated unit keys, e.g. s0000_kinect_f0000 (default: all)")
    p.add_argument("--scenes", default=None, help="with --root: scene ids, e.g. 0-2 (default: every scene)")
    p.add_argument("--camera", default=None,
                   help="with --root: camera(s), kinect and/or realsense (default: the root's only camera; "
                        "required when the scenes hold both)")
    p.add_argument("--frames", default="0", help="with --root: frame ids, e.g. 0-1")
    p.add_argument("--sample", type=int, default=20, help="grasps per label class and unit (0 = every grasp)")
    p.add_argument("--friction", default="0.2,0.4,0.8,1.2", help="frictions, one trial per grasp each")
    p.add_argument("--bins", default="0,0.25,0.5,0.75,1", help="feasible score bin edges")
    p.add_argument("--grip-force", type=float, default=None, help="finger force limit in N (default 20)")
    p.add_argument("--density", type=float, default=None, help="object density kg/m^3 (default 500)")
    p.add_argument("--shake", action="store_true", help="shake the lifted object (x then y) before judging")
    p.add_argument("--decomposition", choices=("coacd", "hull"), default="coacd",
                   help="non-convex objects: CoACD convex parts (cached) or their convex hull (fast, coarse)")
    p.add_argument("--cache-dir", default=None, help="convex decomposition cache (default $GTG_SIM_CACHE or "
                                                     "~/.cache/gtg-data/coacd; never inside the root)")
    p.add_argument("--seed", type=int, default=0, help="sampling and trial seed")
    p.add_argument("--out", required=True, help="output folder")
    add_fanout_flags(p, policy="raise", no_dask=True)
    p.set_defaults(func=run)


def run(args) -> int:
    from dataclasses import replace

    from gtg_data.ids import parse_ids
    from gtg_data.sim.config import SimConfig
    from gtg_data.sim.run import format_summary, format_throughput, run_simulate

    scheduler = scheduler_of(args)
    cfg = SimConfig(frictions=_floats(args.friction, "friction"))
    if args.grip_force is not None:
        cfg = replace(cfg, hand=replace(cfg.hand, grip_force=args.grip_force))
    if args.density is not None:
        cfg = replace(cfg, world=replace(cfg.world, density=args.density))
    if args.shake:
        cfg = replace(cfg, trial=replace(cfg.trial, shake=True))
    cfg = replace(cfg, decomp=replace(cfg.decomp, method=args.decomposition,
                                      **({} if args.cache_dir is None else {"cache_dir": args.cache_dir})))
    units = [u.strip() for u in args.units.split(",") if u.strip()] if args.units else None
    scenes = parse_ids(args.scenes, "--scenes") if args.scenes else None
    cameras = ()
    if args.root:
        from gtg_data.cameras import resolve_cameras

        cameras = resolve_cameras(args.camera, args.root, scenes=scenes)
    s = run_simulate(args.out, store=args.store, root=args.root if args.root else args.model_root, units=units,
                     scenes=scenes, cameras=cameras,
                     frames=parse_ids(args.frames, "--frames"), sample=args.sample, config=cfg,
                     score_edges=_floats(args.bins, "bins"), seed=args.seed,
                     workers=args.workers, scheduler=scheduler)
    print(format_summary(s))
    print(f"{format_throughput(s)} -> {args.out}")
    return 0
