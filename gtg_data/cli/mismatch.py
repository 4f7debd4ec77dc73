"""`gtg-data mismatch`: GraspNet's original dense labels against labels recomputed with a gripper model."""

from __future__ import annotations

from gtg_data.cli._help import DefaultsHelpFormatter
from gtg_data.cli._workers import add_fanout_flags, scheduler_of


def register(subparsers) -> None:
    from gtg_data.analysis.config import SAMPLING_MODES, X_AXES, MismatchConfig

    d = MismatchConfig()
    p = subparsers.add_parser(
        "mismatch",
        help="compare GraspNet's dense labels with labels recomputed by a gripper model (paper fig. mismatch)",
        description=(
            "Sample GraspNet-1Billion dense grasp labels per scene (streamed one object at a time), expand them "
            "into camera-frame grasps of the chosen frames, recompute each with a gripper model (evaluator, "
            "baseline, full_body or a gripper TOML) and write OUT/mismatch.parquet (one row per grasp and frame), "
            "OUT/summary.json (confusion matrices, share of originally valid grasps found colliding per object "
            "and gripper part, skipped objects) and the figures OUT/mismatch.png and OUT/label_histogram.png. "
            "Units (scene x camera x frames) run in parallel with dask."
        ),
        formatter_class=DefaultsHelpFormatter,
    )
    p.add_argument("--root", required=True, help="GraspNet root (scenes/, models/, grasp_label/, collision_label/)")
    p.add_argument("--scenes", required=True, help="scene ids, e.g. 0-9 or 0,5,100-102")
    p.add_argument("--camera", default=None,
                   help="camera(s): kinect, realsense or kinect,realsense (default: the root's only camera; "
                        "required when the scenes hold both)")
    p.add_argument("--frames", default="0", help="frame (annotation) ids, e.g. 0 or 0-255")
    p.add_argument("--gripper", default="full_body", help="evaluator | baseline | full_body | path to a gripper TOML")
    p.add_argument("--sample", type=int, default=d.sample, help="grasps drawn per scene (0 = every entry)")
    p.add_argument("--sampling", choices=SAMPLING_MODES, default=d.sampling,
                   help="stratified: --valid-fraction of the sample from originally valid entries; uniform: over "
                        "all entries; valid: originally valid entries only")
    p.add_argument("--valid-fraction", type=float, default=d.valid_fraction, help="valid share of a stratified sample")
    p.add_argument("--seed", type=int, default=d.seed, help="sampling seed (scene s uses [seed, s])")
    p.add_argument("--fric-thresh", type=float, default=d.fric_thresh,
                   help="mu threshold of the 'valid at mu <= thresh' variant (graspnetAPI loadGrasp)")
    p.add_argument("--x-axis", choices=X_AXES, default=d.x_axis, help="mismatch figure x: GraspNet score or raw mu")
    p.add_argument("--frames-per-unit", type=int, default=d.frames_per_unit,
                   help="frames per dask task (more = fewer label reads, less parallelism)")
    p.add_argument("--chunk", type=int, default=d.chunk, help="grasps per relabel call")
    p.add_argument("--pose-tolerance", type=float, default=d.pose_tolerance,
                   help="metres within which a collision verdict counts as undecided by GraspNet's 4-decimal poses "
                        "(agreement class frame_dependent; 0 turns it off)")
    p.add_argument("--out", required=True, help="output folder")
    add_fanout_flags(p, policy="raise", no_dask=True)
    p.add_argument("--mcap", default=None,
                   help="also write the mismatching grasps of each confusion cell to this Foxglove MCAP "
                        "(colour = original label vs recomputed label, colliding part highlighted; "
                        "docs/inspection.md)")
    p.add_argument("--mcap-per-cell", type=int, default=20, help="grasps per confusion cell in --mcap")
    p.add_argument("--mcap-cells", choices=("mismatching", "all"), default="mismatching",
                   help="draw only the disagreeing cells, or all six (original valid/invalid x recomputed class)")
    p.set_defaults(func=run)


def run(args) -> int:
    from gtg_data.analysis import MismatchConfig, run_mismatch
    from gtg_data.cameras import resolve_cameras
    from gtg_data.config import override
    from gtg_data.ids import parse_ids

    scenes = list(parse_ids(args.scenes, "--scenes"))
    cameras = list(resolve_cameras(args.camera, args.root, scenes=scenes))
    config = override(MismatchConfig(), {
        "sample": args.sample, "sampling": args.sampling, "valid_fraction": args.valid_fraction, "seed": args.seed,
        "fric_thresh": args.fric_thresh, "chunk": args.chunk, "frames_per_unit": args.frames_per_unit,
        "x_axis": args.x_axis, "pose_tolerance": args.pose_tolerance})
    scheduler = scheduler_of(args)
    if args.mcap and args.mcap_per_cell < 0:
        raise ValueError(f"--mcap-per-cell must be >= 0, got {args.mcap_per_cell}")
    s = run_mismatch(args.root, scenes, args.out, cameras=cameras,
                     frames=list(parse_ids(args.frames, "--frames")), gripper=args.gripper, config=config,
                     workers=args.workers, scheduler=scheduler)
    ov = s["originally_valid"]
    share = ov["share_colliding"]
    print(f"{s['grasps']} grasps ({s['units']} units, {s['wall_seconds']:.1f} s, "
          f"{s['grasps_per_second'] or 0:.0f} grasps/s) -> {args.out}")
    print(f"originally valid: {ov['grasps']}, found colliding: {ov['colliding']}"
          + (f" ({100 * share:.1f} %)" if share is not None else "")
          + f", empty: {ov['empty']}, feasible: {ov['share_feasible'] if ov['share_feasible'] is not None else '-'}")
    ag = s["agreement"]["counts"]
    print(f"labels reproduced: {ag['agree']}, beyond the label grid: {ag['beyond_label_grid']}, numerical "
          f"boundary (float32 contact {ag['float32_contact']}, frame dependent {ag['frame_dependent']}), "
          f"disagreeing: {ag['disagree']}")
    if ov["colliding_by_part"]:
        print("colliding part: " + ", ".join(f"{k} {v}" for k, v in ov["colliding_by_part"].items()))
    if s["skipped"]:
        print(f"skipped {len(s['skipped'])} object(s); see summary.json")
    if args.mcap:
        from gtg_data.views import colors
        from gtg_data.views.mismatch import write_mismatch_mcap

        cells = colors.MISMATCHING_CELLS if args.mcap_cells == "mismatching" else colors.MISMATCH_CELL_NAMES
        m = write_mismatch_mcap(args.out, args.mcap, root=args.root, per_cell=args.mcap_per_cell, seed=args.seed,
                                cells=cells)
        print(f"mcap: {m['grasps']} grasp(s) of {m['units']} unit(s) ("
              + ", ".join(f"{k} {v}" for k, v in m["cells"].items()) + f") -> {m['out']}")
    return 0
