"""`gtg-data predict`: score grasp candidates with a trained ensemble and write graspnet-baseline dumps."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from gtg_data.cameras import CAMERAS

DESCRIPTION = """Predict grasps with a trained ensemble (the run folder of `gtg-data train`). Inputs, one of:
  a dataset frame        --root ROOT --scene S --camera C --frame F   (or --scenes/--frames for many frames)
  a lone frame folder    --frame-dir DIR   (graspnet-baseline demo layout: color.png, depth.png, meta.mat
                                            [, workspace_mask.png]; intrinsics and depth factor from meta.mat)
  a depth image          --depth depth.png --intrinsics K.npy [--mask mask.png] [--factor-depth 1000]
  a point cloud          --cloud cloud.npy|cloud.ply --camera C       (GPG on the cloud only, no inpainting)
Camera (the dump's <camera> folder): --camera, else for --root the root's only camera (required when it holds
both), else the GraspNet camera whose intrinsics the frame has (--frame-dir, --depth); a cloud needs --camera.
Candidates: dual-cloud GPG + NMS (depth inputs); graphs: inside/outside FPS 70+70, kNN 5, as the store's
recipe (recorded in the run's ensemble.json; --recipe overrides); score: mean of the ensemble. Writes
DUMP/scene_XXXX/<camera>/NNNN.npy ((N,17) float32, sorted by score, score column = ensemble score) that
`gtg-data evaluate` and the official evaluator read, and NNNN.png beside it: the top grasps drawn on the
colour image (on the cloud for --depth/--cloud), coloured over the drawn grasps' score range, titled with what
the frame is. Lone inputs are written as scene --scene (default 0), frame --frame (default 0).
The summary (JSON on stdout) says what the model was trained on ("model": members, epochs, graphs, real or
synthesized scenes, recipe) and, in "hint" and on stderr, when the input differs from that (a model trained on
synthesized scenes scoring a real frame) or the training was brief."""


def register(subparsers) -> None:
    p = subparsers.add_parser("predict", help="score grasps with a trained ensemble into a dump folder",
                              description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", type=Path, required=True, help="training run folder (holding ensemble.json)")
    p.add_argument("--dump", type=Path, required=True, help="output dump folder")
    p.add_argument("--root", type=Path, help="GraspNet root (real or synthesized)")
    p.add_argument("--camera", choices=CAMERAS, default=None,
                   help="camera (default: with --root the root's only camera, required when it holds both; "
                        "else from the intrinsics; needed with --cloud)")
    p.add_argument("--scene", type=int, help="scene id (with --root)")
    p.add_argument("--frame", type=int, help="frame id (with --root and --scene)")
    p.add_argument("--scenes", help="many scenes, e.g. '100-109' (with --root)")
    p.add_argument("--frames", help="frame ids, e.g. '0-3' or '0,10,20' (default: every frame on disk)")
    p.add_argument("--frame-dir", type=Path, help="lone frame folder: color.png, depth.png, meta.mat[, workspace_mask.png]")
    p.add_argument("--depth", type=Path, help="depth PNG (uint16)")
    p.add_argument("--intrinsics", type=Path, help="(3,3) camera matrix .npy (with --depth)")
    p.add_argument("--mask", type=Path, help="workspace mask PNG (with --depth; default: every valid pixel)")
    p.add_argument("--factor-depth", type=float, default=1000.0, help="depth PNG units per metre (default 1000)")
    p.add_argument("--cloud", type=Path, help="camera-frame point cloud .npy (P,3) or .ply")
    p.add_argument("--recipe", type=Path, help="pipeline recipe TOML for candidates/graphs (default: recorded)")
    p.add_argument("--sample-on", choices=("cloud", "objects"), default=None,
                   help="where GPG draws its samples: the whole cloud (the paper's) or points off the table plane "
                        "and away from the workspace border (default: the recipe's [candidates.gpg] sample_on)")
    p.add_argument("--batch-size", type=int, default=None,
                   help="graphs per scoring batch (default: the measured best for this machine)")
    p.add_argument("--scoring", choices=("auto", "flat", "fused", "plain"), default="auto",
                   help="scoring form (same scores): auto = the fastest on this machine, measured once and cached "
                        "(default); flat = CPU kernels; fused = members stacked (GPU); plain = member by member")
    p.add_argument("--threads", type=int, default=None, help="CPU threads for scoring and the kernels (default: all)")
    p.add_argument("--seed", type=int, default=0, help="candidate sampling seed (default 0)")
    p.add_argument("--device", choices=("auto", "cpu", "cuda"), default="auto",
                   help="where the ensemble scores (auto: CUDA when present)")
    p.add_argument("--plot-top", type=int, default=30, help="grasps drawn in the PNG (0: no PNG; default 30)")
    p.add_argument("--members", help="use only these ensemble members, e.g. '0' (default: all)")
    p.add_argument("--timings", action="store_true",
                   help="print the wall time of every stage to stderr (start-up counts from the CLI's import)")
    p.set_defaults(func=run)


def _single_out(args, grasps, points, scene: int, frame: int, camera: str, what: str, rgb=None, K=None) -> dict:
    from gtg_data.predict import plot_top_grasps, write_dump

    path = write_dump(args.dump, grasps, scene=scene, camera=camera, frame=frame)
    if args.plot_top:
        plot_top_grasps(path.with_suffix(".png"), points, grasps, top=args.plot_top, title=f"top grasps, {what}",
                        rgb=rgb, K=K)
    return {"source": what, "path": str(path), "num_grasps": len(grasps),
            "top_scores": [round(float(s), 4) for s in grasps.scores[:5]]}


def _camera_from_k(args, K, what: str) -> str:
    from gtg_data.graspnet.constants import camera_from_intrinsics

    if args.camera:
        return args.camera
    cam = camera_from_intrinsics(K)
    if cam is None:
        raise ValueError(f"{what}: the intrinsics are neither GraspNet camera's; name the camera with --camera")
    return cam


def _trained_on(ensemble_json: dict, input_kind: str) -> dict:
    """{"model": what the ensemble was trained on, "hint": ...} for the summary; the hint also goes to stderr."""
    import sys

    from gtg_data.train.provenance import data_hint, training_summary

    trained = training_summary(ensemble_json)
    hint = data_hint(trained, input_kind)
    if hint:
        print(f"gtg-data predict: note: {hint}", file=sys.stderr)
    return {"model": trained["text"], **({"hint": hint} if hint else {})}


def run(args) -> int:
    import sys
    import time

    from gtg_data.cli import main as cli_main
    from gtg_data.timing import NULL_TIMER, StageTimer

    start = cli_main.START
    timer = StageTimer() if args.timings else NULL_TIMER
    timer.add("start-up", time.perf_counter() - start)
    try:
        return _run(args, timer)
    finally:
        if args.timings:
            print(timer.table(time.perf_counter() - start), file=sys.stderr)


def _run(args, timer) -> int:
    with timer.stage("imports"):  # the stages' libraries (numba, SciPy, OpenCV): timed apart; no torch on the CPU
        import numpy as np

        import gtg_data.candidates  # noqa: F401
        import gtg_data.graphs  # noqa: F401
        from gtg_data.config import override
        from gtg_data.ids import parse_ids
        from gtg_data.predict import PredictConfig, Predictor, load_cloud_file, predict_frames

    modes = [bool(args.root), bool(args.frame_dir), bool(args.depth), bool(args.cloud)]
    if sum(modes) != 1:
        raise ValueError("give exactly one input: --root (dataset frames), --frame-dir, --depth (+ --intrinsics) "
                         "or --cloud")
    if args.cloud and not args.camera:
        raise ValueError("--cloud needs --camera kinect|realsense (the dump folder it is written under)")
    with timer.stage("load model"):
        cfg = override(PredictConfig(), {"batch_size": args.batch_size, "seed": args.seed, "device": args.device,
                                         "plot_top": args.plot_top, "scoring": args.scoring})
        members = parse_ids(args.members, "--members") if args.members else None
        predictor = Predictor(args.model, members=members, device=args.device, recipe=args.recipe, config=cfg,
                              threads=args.threads, sample_on=args.sample_on)
    cfg, pcfg, ensemble_json = predictor.config, predictor.pipeline_config, predictor.ensemble_json
    if args.root:
        if args.scenes:
            scenes = list(parse_ids(args.scenes, "--scenes"))
        elif args.scene is not None:
            scenes = [args.scene]
        else:
            raise ValueError("--root needs --scene (and --frame) or --scenes")
        frames = list(parse_ids(args.frames, "--frames")) if args.frames else ([args.frame] if args.frame is not None else None)
        from gtg_data.cameras import resolve_camera

        camera = resolve_camera(args.camera, args.root, scenes=scenes)
        out = predict_frames(args.root, scenes, camera, frames=frames, ensemble=predictor, pipeline_config=pcfg,
                             dump=args.dump, config=cfg)
        from gtg_data.synth.dataset import is_synthetic_root

        kind = "synthetic" if is_synthetic_root(args.root) else "real"
        print(json.dumps({"dump": str(args.dump), "frames": out, **_trained_on(ensemble_json, kind)}, indent=2))
        return 0
    scene = args.scene if args.scene is not None else 0
    frame = args.frame if args.frame is not None else 0
    rgb = K = None
    if args.frame_dir:
        from gtg_data.graspnet import load_frame_dir

        with timer.stage("read inputs"):
            fr = load_frame_dir(args.frame_dir, camera=args.camera)
        grasps, points = predictor.predict_depth(fr.depth, fr.intrinsics, fr.workspace_mask, timer=timer)
        camera, what, rgb, K = fr.camera, fr.description, fr.rgb, fr.intrinsics
    elif args.depth:
        with timer.stage("read inputs"):
            raw, K, mask = _read_depth_inputs(args)
        camera = _camera_from_k(args, K, f"--intrinsics {args.intrinsics}")
        grasps, points = predictor.predict_depth(raw.astype(np.float32) / args.factor_depth, K, mask, timer=timer)
        what, K = f"depth {args.depth.name} ({camera})", None  # no colour image: drawn on the cloud
    else:
        camera = args.camera
        with timer.stage("read inputs"):
            cloud = load_cloud_file(args.cloud)
        grasps, points = predictor.predict_cloud(cloud, timer=timer)
        what = f"cloud {args.cloud.name} ({camera})"
    with timer.stage("write dump + plot"):
        out = _single_out(args, grasps, points, scene, frame, camera, what, rgb, K)
    print(json.dumps({**out, **_trained_on(ensemble_json, "real")}, indent=2))  # a lone input: a capture, taken as real
    return 0


def _read_depth_inputs(args):
    """(uint16 depth, K (3,3), workspace mask or None) of --depth/--intrinsics/--mask."""
    import cv2
    import numpy as np

    if not args.intrinsics:
        raise ValueError("--depth needs --intrinsics K.npy")
    raw = cv2.imread(str(args.depth), cv2.IMREAD_UNCHANGED)
    if raw is None or raw.ndim != 2:
        raise ValueError(f"--depth {args.depth}: not a single-channel PNG")
    K = np.load(args.intrinsics, allow_pickle=False)
    if K.shape != (3, 3):
        raise ValueError(f"--intrinsics {args.intrinsics}: expected a (3,3) matrix, got {K.shape}")
    mask = None
    if args.mask:
        m = cv2.imread(str(args.mask), cv2.IMREAD_UNCHANGED)
        if m is None or m.shape[:2] != raw.shape:
            raise ValueError(f"--mask {args.mask}: unreadable or not the depth image's size {raw.shape}")
        mask = (m if m.ndim == 2 else m[..., 0]) > 0
    return raw, K, mask
