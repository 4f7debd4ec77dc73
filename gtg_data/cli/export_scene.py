"""`gtg-data export-scene`: captures of an MCAP session as GraspNet-layout frames."""

from __future__ import annotations

from gtg_data.cli._incomplete import EXIT_INCOMPLETE, warn_incomplete


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "export-scene", help="write the captures of an MCAP session as frames in the GraspNet layout",
        description="Writes OUT/scenes/scene_XXXX/kinect/{depth,rgb,label,meta}/NNNN.* plus camK.npy, "
                    "camera_poses.npy and cam0_wrt_table.npy (one scene per session scene), readable by "
                    "gtg_data.graspnet. --fit graspnet (default) resamples into the 1280x720 frame the reader "
                    "requires (nearest neighbour, intrinsics adjusted); --fit native keeps the capture size. "
                    "A truncated or damaged session exports its intact captures; the lost byte and time ranges "
                    f"are reported on stderr. Exit status: 0 complete, {EXIT_INCOMPLETE} the session is incomplete "
                    "(only the intact captures were written), 2 error (e.g. not an MCAP file).")
    p.add_argument("session", help="session .mcap")
    p.add_argument("out", help="output GraspNet root folder")
    p.add_argument("--fit", choices=("graspnet", "native"), default="graspnet", help="image size policy")
    p.set_defaults(func=run)


def run(args) -> int:
    from gtg_data.cell.export import export_scene

    result = export_scene(args.session, args.out, fit=args.fit)
    for f in result.folders:
        print(f)
    return warn_incomplete(result.log, "export-scene", f"exported the intact captures only ({result.summary})")
