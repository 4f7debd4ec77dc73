"""`gtg-data run RECIPE`: build (or complete, or relabel) a graph store from a recipe with dask."""

from __future__ import annotations

from gtg_data.cli._workers import add_fanout_flags, scheduler_of


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "run",
        help="build the relabelled graph store of a recipe (pipelines/*.toml) with dask",
        description=(
            "Run load -> cloud/inpainting -> GPG x2 + NMS -> relabel -> graphs -> write as one dask task per "
            "unit (scene x camera x frame). Units already committed with the same settings are skipped; "
            "units whose candidates match but whose label settings changed are only relabelled. Failed "
            "units are recorded in the store manifest and make the exit status 1."
        ),
    )
    p.add_argument("recipe", help="recipe TOML, e.g. pipelines/graspnet-gtg2.toml")
    p.add_argument("--root", help="GraspNet root (overrides the recipe's `root`)")
    p.add_argument("--synth-out", metavar="DIR",
                   help="synthesize the recipe's [synth] scenes into DIR (new, empty, or written by gtg-data synth) "
                        "and read them as the root; synthesis never writes into a --root")
    p.add_argument("--no-synth", action="store_true", help="ignore the recipe's [synth] table and read --root as it is")
    p.add_argument("--store", help="output store path or zarr/fsspec URL (overrides the recipe's `store`)")
    p.add_argument("--scenes", help="scene ids, e.g. 0-99 or 0-9,20 (overrides [load].scenes)")
    p.add_argument("--cameras", help="cameras, e.g. kinect,realsense (overrides [load].cameras)")
    p.add_argument("--frames", help="frame (annotation) ids, e.g. 0 or 0-255 (overrides [load].frames)")
    p.add_argument("--gripper", help="gripper model of the labels: evaluator | baseline | full_body | path to a "
                                     "gripper TOML (overrides [label].gripper)")
    add_fanout_flags(p, policy="record", workers_default=None,
                     workers_help="LocalCluster worker processes (0 = CPU cores; overrides [run].workers)")
    p.add_argument("--force", action="store_true", help="rebuild every unit, even committed ones")
    p.set_defaults(func=run)


def run(args) -> int:
    from gtg_data.pipeline import load_recipe, run_pipeline, with_overrides

    cfg = with_overrides(load_recipe(args.recipe), root=args.root, store=args.store, scenes=args.scenes,
                         cameras=args.cameras, frames=args.frames, workers=args.workers,
                         scheduler=scheduler_of(args), gripper=args.gripper, synth_out=args.synth_out,
                         no_synth=args.no_synth)
    summary = run_pipeline(cfg, force=args.force)
    print(summary.format())
    return 0 if summary.ok else 1
