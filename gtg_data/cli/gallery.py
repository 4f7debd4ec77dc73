"""`gtg-data gallery`: PNG close-ups of K grasps per label class (store unit) or confusion cell (mismatch run)."""

from __future__ import annotations

from gtg_data.cli._help import DefaultsHelpFormatter


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "gallery", help="PNG close-ups of K grasps per label class or confusion cell, with an index.html grid",
        description=(
            "For a store unit (STORE --unit SCENE/CAMERA/FRAME) draws K grasps per label class: the scene points "
            "that decide the label (from the dataset root; points inside a gripper box circled) and the graph nodes "
            "(+, inside blue, outside grey) in the gripper frame with the gripper's boxes in three orthogonal views. "
            "For a mismatch run (--mismatch DIR, the --out folder of `gtg-data mismatch`) draws K grasps per "
            "confusion cell (original validity -> recomputed class) with the relabeller's scene points, points "
            "inside a gripper box and the first colliding part highlighted. Captions give the label and mu; "
            "OUT/index.html lays the PNGs out in a grid."),
        formatter_class=DefaultsHelpFormatter,
    )
    p.add_argument("store", nargs="?", default=None, help="gtg-data store (with --unit)")
    p.add_argument("--unit", default=None, help="SCENE/CAMERA/FRAME of the store, e.g. 0/kinect/0")
    p.add_argument("--where", default=None, help="row filter on the store unit (as `gtg-data view --where`)")
    p.add_argument("--mismatch", default=None, help="output folder of `gtg-data mismatch` instead of a store")
    p.add_argument("--root", default=None, help="GraspNet root of the mismatch run or the store, for the scene "
                                                "points (default: the one it recorded)")
    p.add_argument("--per-cell", type=int, default=6, help="grasps per label class / confusion cell")
    p.add_argument("--seed", type=int, default=0, help="seed of the per-cell draw")
    p.add_argument("--out", required=True, help="output folder (PNGs, index.html, gallery.json)")
    p.set_defaults(func=run)


def run(args) -> int:
    from gtg_data.views.gallery import gallery_from_mismatch, gallery_from_store

    if (args.mismatch is None) == (args.store is None):
        raise ValueError("give either STORE --unit SCENE/CAMERA/FRAME or --mismatch DIR")
    if args.mismatch is not None:
        if args.unit or args.where:
            raise ValueError("--unit and --where apply to a store, not to --mismatch")
        s = gallery_from_mismatch(args.mismatch, args.out, per_cell=args.per_cell, seed=args.seed, root=args.root)
    else:
        if not args.unit:
            raise ValueError("a store gallery needs --unit SCENE/CAMERA/FRAME")
        s = gallery_from_store(args.store, args.unit, args.out, per_cell=args.per_cell, seed=args.seed,
                               where=args.where, root=args.root)
    n = sum(len(v) for v in s["sections"].values())
    print(f"{n} close-up(s) in {len(s['sections'])} group(s): "
          + ", ".join(f"{k} {len(v)}" for k, v in s["sections"].items()) + f" -> {s['index']}")
    return 0
