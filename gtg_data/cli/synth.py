"""`gtg-data synth`: write synthetic GraspNet-layout scenes (a thin layer over gtg_data.synth.synthesize)."""

from __future__ import annotations

import argparse
import json
import logging

from gtg_data.config import from_dict, load_toml

log = logging.getLogger(__name__)


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "synth",
        help="synthesize GraspNet-layout scenes (procedural objects, ray-cast RGB-D)",
        description=(
            "Write N synthetic scenes in the GraspNet-1Billion folder layout (scenes/, models/) that the reader "
            "reads like the real dataset: cluttered watertight objects on a table, F frames per camera rendered "
            "by ray casting, optional sensor noise. Each scene appears only once complete."
        ),
    )
    p.add_argument("out", help="dataset root to write (created if missing)")
    p.add_argument("--scenes", type=int, default=2, help="number of scenes (default 2)")
    p.add_argument("--frames", type=int, default=4, help="frames per camera, indices 0..F-1 (default 4)")
    p.add_argument("--seed", type=int, default=0, help="random seed; output is deterministic for it (default 0)")
    p.add_argument("--first-scene", type=int, default=0, help="id of the first scene written (default 0)")
    p.add_argument("--objects", default=None, metavar="DIR",
                   help="folder of object meshes (.obj/.ply/.stl/.off/.glb) to use instead of the procedural "
                        "catalogue; all are checked first, every problem is listed, sound repairs are made "
                        "(optional DIR/objects.toml: [[object]] file, scale, name, units)")
    p.add_argument("--units", choices=("auto", "m", "cm", "mm"), default="auto",
                   help="units of the --objects meshes (default auto: the unit giving a 1-40 cm object)")
    p.add_argument("--scale", type=float, default=None,
                   help="file units -> metres factor for every --objects mesh (instead of --units)")
    p.add_argument("--no-repair", action="store_true",
                   help="refuse open or multi-body --objects meshes instead of repairing them")
    p.add_argument("--skip-refused", action="store_true",
                   help="go on with the usable --objects meshes; the refused ones are listed with their reasons "
                        "(summary and models/objects.json). Default: any refused file stops the run")
    p.add_argument("--follow-links", action="store_true",
                   help="accept symbolic links in the --objects folder that point outside it (refused otherwise)")
    p.add_argument("--check", action="store_true",
                   help="only check the --objects folder: one line per file (accepted / repaired / refused and "
                        "why); writes nothing; exit status 1 when a file is refused")
    p.add_argument("--cameras", default="kinect,realsense", help="comma-separated cameras (default kinect,realsense)")
    p.add_argument("--no-noise", action="store_true", help="exact depth: no sensor noise, holes or dropped edges")
    p.add_argument("--dense-labels", action="store_true",
                   help="also write grasp_label/ and collision_label/ (gtg_data.labels.dense)")
    p.add_argument("--config", default=None, metavar="TOML",
                   help="TOML file with a [synth] table of SynthConfig fields (optional)")
    p.set_defaults(func=run)


def _check(folder, objects_config) -> int:
    from gtg_data.synth.objects import inspect_objects

    _, problems, rows = inspect_objects(folder, objects_config)
    width = max(len(r[0]) for r in rows)
    for name, status, detail in rows:
        print(f"{name:<{width}}  {status:<8}  {detail}")
    counts = {k: sum(r[1] == k for r in rows) for k in ("accepted", "repaired", "refused")}
    print(f"{len(rows)} file(s): {counts['accepted']} accepted as given, {counts['repaired']} repaired, "
          f"{counts['refused']} refused")
    for p in problems:
        if not any(p == f"{r[0]}: {r[2]}" for r in rows):
            print(f"problem: {p}")
    return 1 if problems else 0


def run(args: argparse.Namespace) -> int:
    from gtg_data.synth import SynthConfig, synthesize
    from gtg_data.synth.objects import ObjectsConfig

    config = SynthConfig()
    if args.config:
        doc = load_toml(args.config)
        config = from_dict(SynthConfig, doc.get("synth", doc), f"{args.config}[synth]")
    cameras = tuple(c.strip() for c in args.cameras.split(",") if c.strip())
    if args.scale is not None and args.units != "auto":
        raise ValueError("give --units or --scale, not both (--scale is the file units -> metres factor)")
    if args.objects is None and (args.scale is not None or args.units != "auto" or args.no_repair
                                 or args.skip_refused or args.follow_links):
        raise ValueError("--units, --scale, --no-repair, --skip-refused and --follow-links apply to --objects "
                         "meshes only")
    objects_config = ObjectsConfig(units=args.units, scale=args.scale, repair=not args.no_repair,
                                   skip_refused=args.skip_refused, follow_links=args.follow_links)
    if args.check:
        if not args.objects:
            raise ValueError("--check needs --objects DIR")
        return _check(args.objects, objects_config)
    ids = synthesize(
        args.out,
        num_scenes=args.scenes,
        frames=args.frames,
        seed=args.seed,
        cameras=cameras,
        objects_dir=args.objects,
        noise=not args.no_noise,
        dense_labels=args.dense_labels,
        config=config,
        first_scene=args.first_scene,
        objects_config=objects_config,
    )
    if args.objects:
        from pathlib import Path

        from gtg_data.synth.objects import OBJECTS_JSON

        path = Path(args.out) / "models" / OBJECTS_JSON
        full = json.loads(path.read_text())
        doc, refused = full["objects"], full.get("refused", [])
        rep = [o for o in doc if o["repaired"]]
        print(f"objects: {len(doc)} accepted ({len(doc) - len(rep)} as given, {len(rep)} repaired)"
              + (f", {len(refused)} refused and left out ({', '.join(r['file'] for r in refused)}; reasons above)"
                 if refused else "") + f", recorded in {path}")
        for o in rep:
            print(f"  repaired {o['file']}: {o['repaired']}")
    print(f"wrote scenes {ids[0]}..{ids[-1]} ({len(cameras)} camera(s) x {args.frames} frame(s)) to {args.out}")
    return 0
