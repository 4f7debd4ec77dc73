"""`gtg-data evaluate`: GraspNet-1Billion AP of a prediction dump folder (graspnet.md §c)."""

from __future__ import annotations

import argparse
from pathlib import Path

from gtg_data.cameras import CAMERA_HELP, CAMERAS
from gtg_data.cli._workers import add_fanout_flags, scheduler_of

DESCRIPTION = """Evaluate predictions in the graspnet-baseline dump layout (DUMP/scene_XXXX/<camera>/NNNN.npy,
(N,17) GraspGroup arrays) with the GraspNet-1Billion protocol: width clip, NMS 3 cm / 30 deg, nearest-object
assignment, top 10 per object, top-50 cut, collision/empty with the evaluator's gripper, force closure on
mu = 0.2..1.2, Precision@k for k = 1..50, AP, AP0.8, AP0.4 per frame, scene and split. The evaluator's
quirks are mirrored unless switched off. Rows the evaluator would silently mis-score (NaN, negative width,
a rotation that is not one, an unknown object id) stop the run naming file and row (--skip-invalid drops
them with a warning). Prints a table; --out writes every per-frame number as JSON."""


def register(subparsers) -> None:
    p = subparsers.add_parser("evaluate", help="GraspNet AP of a prediction dump folder", description=DESCRIPTION,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("dump", type=Path, help="dump folder holding scene_XXXX/<camera>/NNNN.npy")
    p.add_argument("--root", type=Path, required=True, help="GraspNet root (real or synthesized)")
    p.add_argument("--camera", choices=CAMERAS, help=CAMERA_HELP)
    sel = p.add_mutually_exclusive_group()
    sel.add_argument("--scenes", help="scene ids, e.g. '100-102,110' (default: every scene of the dump)")
    sel.add_argument("--split", choices=("test_seen", "test_similar", "test_novel", "test", "train"),
                     help="a GraspNet split (scenes of the split found in the root)")
    p.add_argument("--frames", help="frame ids, e.g. '0-3' (default: every frame of the camera on disk)")
    add_fanout_flags(p, policy="raise", workers_default=1,
                     workers_help="parallel processes (default 1: in this process; more: a dask LocalCluster)")
    p.add_argument("--out", type=Path, help="write the full results as JSON here")
    p.add_argument("--skip-invalid", action="store_true",
                   help="drop malformed rows with a warning instead of stopping with an error")
    p.add_argument("--max-grasps", type=int, default=None,
                   help="refuse a dump file of more rows than this, unread (default 1,000,000: ~68 MB; a "
                        "frame's file is evaluated in memory)")
    p.add_argument("--gripper", default="evaluator", help="gripper model name or TOML path (default evaluator)")
    p.add_argument("--no-ties", action="store_true", help="cut exactly 50 grasps (switch quirk 6 off)")
    p.add_argument("--drop-collided", action="store_true",
                   help="remove collided/empty grasps from the ranking (switch quirk 2 off)")
    p.add_argument("--empty-own-object", action="store_true",
                   help="count only the assigned object's points for the empty test (switch quirk 5 off)")
    p.add_argument("--contact-at-grasp-point", action="store_true",
                   help="close the jaws at the grasp point, not the fingertips (switch quirk 7 off)")
    p.add_argument("--max-assign-distance", type=float,
                   help="grasps farther than this (m) from every object count as unassigned (quirk 4 off)")
    p.add_argument("--contacts", choices=("sdf", "mesh"), default="sdf",
                   help="force-closure contacts: on models/XXX/textured.sdf as the official evaluator finds them, "
                        "or rays on the mesh with face normals (better geometry, not the official answer)")
    p.set_defaults(func=run)


def _scene_ids(args) -> list[int]:
    from gtg_data.graspnet import SPLITS, GraspNetRoot
    from gtg_data.ids import parse_ids

    on_disk = set(GraspNetRoot(args.root).scene_ids)
    if args.scenes:
        return list(parse_ids(args.scenes, "--scenes"))
    if args.split:
        ids = [s for s in SPLITS[args.split] if s in on_disk]
        if not ids:
            raise ValueError(f"no scene of split {args.split} in {args.root}")
        return ids
    dumped = sorted(int(p.name[6:]) for p in Path(args.dump).glob("scene_*") if (p / args.camera).is_dir()
                    and p.name[6:].isdigit())
    if not dumped:
        raise ValueError(f"{args.dump}: no scene_XXXX/{args.camera}/ folders")
    return dumped


def run(args) -> int:
    from gtg_data.config import override
    from gtg_data.evaluation import EvalConfig, evaluate_dump, format_results
    from gtg_data.files import write_json
    from gtg_data.ids import parse_ids

    config = override(EvalConfig(), {
        "gripper": args.gripper,
        "keep_ties": not args.no_ties,
        "collided_in_ranking": not args.drop_collided,
        "empty_points": "object" if args.empty_own_object else "all",
        "contact_at_fingertip": not args.contact_at_grasp_point,
        "assign_max_distance": args.max_assign_distance,
        "contacts": args.contacts,
        "max_grasps": args.max_grasps,
    })
    from gtg_data.cameras import resolve_camera

    args.camera = resolve_camera(args.camera, args.root,
                                 scenes=parse_ids(args.scenes, "--scenes") if args.scenes else None)
    res = evaluate_dump(args.dump, args.root, camera=args.camera, scenes=_scene_ids(args),
                        frames=parse_ids(args.frames, "--frames") if args.frames else None,
                        workers=args.workers, scheduler=scheduler_of(args), config=config,
                        on_invalid="skip" if args.skip_invalid else "error")
    print(format_results(res))
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        write_json(args.out, res, indent=1)
        print(f"wrote {args.out}")
    return 0
