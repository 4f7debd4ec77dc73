"""`gtg-data synth`: write synthetic GraspNet-layout scenes (a thin layer over gtg_data.synth.synthesize)."""

from __future__ import annotations

import argparse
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
                   help="folder of watertight .obj/.ply/.stl meshes in metres to use instead of the procedural catalogue")
    p.add_argument("--cameras", default="kinect,realsense", help="comma-separated cameras (default kinect,realsense)")
    p.add_argument("--no-noise", action="store_true", help="exact depth: no sensor noise, holes or dropped edges")
    p.add_argument("--dense-labels", action="store_true",
                   help="also write grasp_label/ and collision_label/ (gtg_data.labels.dense)")
    p.add_argument("--config", default=None, metavar="TOML",
                   help="TOML file with a [synth] table of SynthConfig fields (optional)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from gtg_data.synth import SynthConfig, synthesize

    config = SynthConfig()
    if args.config:
        doc = load_toml(args.config)
        config = from_dict(SynthConfig, doc.get("synth", doc), f"{args.config}[synth]")
    cameras = tuple(c.strip() for c in args.cameras.split(",") if c.strip())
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
    )
    print(f"wrote scenes {ids[0]}..{ids[-1]} ({len(cameras)} camera(s) x {args.frames} frame(s)) to {args.out}")
    return 0
