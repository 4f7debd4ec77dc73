"""`gtg-data candidates`: grasp candidates for one frame or cloud (a thin layer over gtg_data.candidates)."""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path

import numpy as np

from gtg_data.errors import GraspNetFormatError
from gtg_data.label_classes import CLASS_NAMES
from gtg_data.open3d_import import load_open3d

log = logging.getLogger(__name__)


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "candidates",
        help="generate grasp candidates (GPG dual-cloud or 4-DoF top-down) for one frame or cloud",
        description=(
            "Generate grasp candidates for one GraspNet frame (--root/--scene/--camera/--frame), a lone frame "
            "folder (--frame-dir, graspnet-baseline demo layout) or a point cloud file (--cloud .npy/.ply, camera "
            "frame). Mode gpg: GPG on the raw and on the Navier-Stokes inpainted cloud, merged with NMS "
            "(5 mm, 1 deg); mode topdown: the heuristic 4-DoF generator. Writes OUT/candidates.npy ((N,17) "
            "float32, GraspNet layout), OUT/provenance.parquet, OUT/candidates.png and OUT/config.json."
        ),
    )
    src = p.add_argument_group("input (one of)")
    src.add_argument("--root", help="GraspNet(-layout) dataset root")
    src.add_argument("--scene", type=int, help="scene id (with --root)")
    src.add_argument("--camera", default=None,
                     help="kinect | realsense (default: with --root the root's only camera, required when it holds "
                          "both; with --frame-dir the camera whose intrinsics meta.mat holds)")
    src.add_argument("--frame", type=int, default=0, help="frame id (default 0)")
    src.add_argument("--frame-dir", help="lone frame folder: color.png, depth.png, meta.mat[, workspace_mask.png]")
    src.add_argument("--cloud", help=".npy (N,3) or .ply point cloud in the camera frame")
    p.add_argument("--out", required=True, help="output folder (created)")
    p.add_argument("--mode", choices=("gpg", "topdown"), default="gpg", help="generator (default gpg)")
    p.add_argument("--num-samples", type=int, default=None, help="GPG samples per cloud (default 1000)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--no-inpaint", action="store_true", help="GPG on the raw cloud only (no inpainting / merge)")
    p.add_argument("--sample-on", choices=("cloud", "objects"), default=None,
                   help="where GPG samples: cloud (paper default) or objects (off the table plane, away from "
                        "the workspace border; for --cloud off the fitted plane only); [candidates.gpg] sample_on")
    p.add_argument("--graspnet-depth", type=float, default=None, help="GraspNet depth column of GPG grasps (default 0.04)")
    p.add_argument("--table-pose", help="topdown: .npy (4,4) T_table<-camera; default: the frame's table pose, "
                                        "else a RANSAC fit of the dominant plane")
    p.add_argument("--config", metavar="TOML", help="TOML with [candidates] (DualCloudConfig: nested [candidates.gpg], "
                                                    "[candidates.cloud], [candidates.inpaint]) and [topdown] tables")
    p.add_argument("--max-plot", type=int, default=40, help="grasps drawn in the PNG, spread over the scene (default 40)")
    p.add_argument("--label", action="store_true",
                   help="with --root: label the candidates with the evaluator's physics (gtg_data.labels), colour "
                        "the PNG by class and print each class's share")
    p.set_defaults(func=run)


def _load_cloud(path: Path) -> np.ndarray:
    if not path.is_file():
        raise GraspNetFormatError(path, "cloud file not found")
    if path.suffix.lower() == ".npy":
        pts = np.load(path, allow_pickle=False)
    elif path.suffix.lower() == ".ply":
        o3d = load_open3d()

        pts = np.asarray(o3d.io.read_point_cloud(str(path)).points)
    else:
        raise ValueError(f"--cloud {path}: expected a .npy or .ply file")
    pts = np.asarray(pts, np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise GraspNetFormatError(path, f"expected an (N, 3) point array, got shape {pts.shape}")
    return pts


def _load_frame(args):
    if args.frame_dir:
        from gtg_data.graspnet import load_frame_dir

        return load_frame_dir(args.frame_dir, camera=args.camera)
    from gtg_data.graspnet import GraspNetRoot

    if args.scene is None:
        raise ValueError("--root needs --scene")
    from gtg_data.cameras import resolve_camera

    camera = resolve_camera(args.camera, args.root, scenes=[args.scene])
    return GraspNetRoot(args.root).scene(args.scene).camera(camera).frame(args.frame)


def run(args: argparse.Namespace) -> int:
    from gtg_data.candidates import (
        DualCloudConfig,
        TopDownConfig,
        cloud_from_depth,
        dual_cloud_candidates,
        generate_gpg,
        generate_topdown,
        prepare_cloud,
        table_frame_from_plane,
    )
    from gtg_data.candidates.plot import plot_candidates
    from gtg_data.config import config_hash, from_dict, load_toml, override, to_dict

    sources = [bool(args.root), bool(args.frame_dir), bool(args.cloud)]
    if sum(sources) != 1:
        raise ValueError("give exactly one input: --root (with --scene), --frame-dir or --cloud")
    dual = DualCloudConfig()
    topdown = TopDownConfig()
    if args.config:
        doc = load_toml(args.config)
        dual = from_dict(DualCloudConfig, doc.get("candidates", {}), f"{args.config}[candidates]")
        topdown = from_dict(TopDownConfig, doc.get("topdown", {}), f"{args.config}[topdown]")
    dual = override(dual, {"gpg.num_samples": args.num_samples, "gpg.graspnet_depth": args.graspnet_depth,
                           "gpg.sample_on": args.sample_on, "use_inpainted": False if args.no_inpaint else None})

    frame = None
    if args.cloud:
        points = _load_cloud(Path(args.cloud))
    else:
        frame = _load_frame(args)
        points = cloud_from_depth(frame.depth, frame.intrinsics, frame.workspace_mask)

    if args.mode == "topdown":
        if args.table_pose:
            T = np.load(args.table_pose, allow_pickle=False)
        elif frame is not None and frame.scene_id is not None:
            T = frame.camera_pose_table
        else:
            log.info("no table pose given: fitting the dominant plane")
            T = table_frame_from_plane(points)
        cs = generate_topdown(points, T, topdown)
        used = {"topdown": to_dict(topdown)}
    elif frame is not None:
        table = frame.camera_pose_table if dual.gpg.sample_on == "objects" and frame.scene_id is not None else None
        cs = dual_cloud_candidates(frame.depth, frame.intrinsics, frame.workspace_mask, config=dual, seed=args.seed,
                                   table_pose=table)
        used = {"candidates": to_dict(dual)}
    else:
        # a bare cloud: sample_on "objects" fits the table plane, no workspace border is known
        cs = generate_gpg(prepare_cloud(points, dual.cloud), dual.gpg, seed=args.seed)
        used = {"candidates": to_dict(dual)}

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    np.save(out / "candidates.npy", cs.grasps.array.astype(np.float32))
    import pyarrow.parquet as pq

    pq.write_table(cs.to_arrow(include_grasps=False), out / "provenance.parquet")
    used["seed"] = args.seed
    used["mode"] = args.mode
    (out / "config.json").write_text(json.dumps({"config": used, "config_hash": config_hash(used)}, indent=2))
    what = frame.description if frame is not None else f"cloud {Path(args.cloud).name}"
    plot_kw = dict(color_by="source", values=cs.provenance["source"]) if args.mode == "gpg" else {}
    if args.label:
        if not args.root:
            raise ValueError("--label needs --root (the object models and poses of a dataset frame)")
        from gtg_data.graspnet import GraspNetRoot
        from gtg_data.labels import SceneModel, relabel

        lab = relabel(cs.grasps, SceneModel.from_frame(frame, GraspNetRoot(args.root)))
        plot_kw = dict(color_by="class", values=lab.cls)
        shares = {n: float((lab.cls == c).mean()) if len(lab.cls) else 0.0 for c, n in CLASS_NAMES.items()}
        print("classes: " + ", ".join(f"{n} {v:.1%}" for n, v in shares.items()))
    rgb = frame.rgb if frame is not None and frame.paths.rgb is not None and frame.paths.rgb.is_file() else None
    plot_candidates(points, cs.grasps, out / "candidates.png", max_grasps=args.max_plot, seed=args.seed,
                    title=f"{len(cs)} {args.mode} candidates, {what}", rgb=rgb,
                    K=frame.intrinsics if frame is not None else None, **plot_kw)
    n_inp = int((cs.provenance["source"] == 1).sum())
    print(f"wrote {len(cs)} candidates ({len(cs) - n_inp} raw, {n_inp} inpainted) to {out}")
    return 0
