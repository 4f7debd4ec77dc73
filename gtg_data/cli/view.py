"""`gtg-data view`: one store unit as a Foxglove MCAP (cloud, gripper boxes per grasp, graphs, object models)."""

from __future__ import annotations

from gtg_data.cli._help import DefaultsHelpFormatter


def register(subparsers) -> None:
    from gtg_data.views.unit import MAX_GRAPHS

    p = subparsers.add_parser(
        "view", help="write one store unit as a Foxglove MCAP: cloud, each grasp's gripper boxes, graphs, models",
        description=(
            "Writes the scene of one unit (scene x camera x frame) of a gtg-data store as an MCAP file with "
            "Foxglove schemas: the point cloud (RGB from the GraspNet root, else the unit's graph nodes), one "
            "SceneUpdate entity per selected candidate drawn as the store gripper's own boxes (fingers, palm, "
            "full-body parts) coloured by label class or score with a fixed colour map, entity metadata "
            "(candidate id, label, score, mu_min, object id, colliding part), the inside/outside graph of each "
            "grasp as its own entity, the object models at their poses, and /tf frames. "
            "Colours, topics and frames: docs/inspection.md."),
        formatter_class=DefaultsHelpFormatter,
    )
    p.add_argument("store", help="gtg-data store (path or URL)")
    p.add_argument("--unit", required=True, help="SCENE/CAMERA/FRAME, e.g. 0/kinect/0 (or a key s0000_kinect_f0000)")
    p.add_argument("--where", default=None,
                   help="row filter, e.g. \"cls == 0 and part_name == 'palm'\" or \"score > 0.5\" (columns: row, "
                        "score, cls, mu_min, object_id, collision, empty, part, part_name, source, n_inside, "
                        "num_nodes, width, depth, height, provenance columns)")
    p.add_argument("--top", type=int, default=None, help="keep the N highest-scoring selected candidates")
    p.add_argument("--sample", type=int, default=None, help="keep N selected candidates drawn uniformly (--seed)")
    p.add_argument("--seed", type=int, default=0, help="seed of --sample")
    p.add_argument("--root", default=None,
                   help="GraspNet root for the RGB cloud and object models (default: the store's recorded root "
                        "when it exists here)")
    p.add_argument("--color", choices=("class", "score"), default="class", help="grasp colour map")
    p.add_argument("--no-graphs", action="store_true", help="leave out the graph entities")
    p.add_argument("--max-graphs", type=int, default=MAX_GRAPHS,
                   help="draw the graphs of at most this many selected grasps (the first in selection order)")
    p.add_argument("--no-models", action="store_true", help="leave out the object models")
    p.add_argument("--out", required=True, help="output .mcap file")
    p.set_defaults(func=run)


def run(args) -> int:
    from gtg_data.views.unit import view_unit

    s = view_unit(args.store, args.unit, args.out, where=args.where, top=args.top, sample=args.sample,
                  seed=args.seed, root=args.root, color_by=args.color, graphs=not args.no_graphs,
                  models=not args.no_models, max_graphs=args.max_graphs)
    if s["graphs"] < s["grasps"] and not args.no_graphs:
        print(f"note: graphs drawn for the first {s['graphs']} of {s['grasps']} grasps (--max-graphs)")
    print(f"{s['unit']}: {s['grasps']} of {s['candidates']} candidates, {s['cloud_points']} cloud points "
          f"({s['cloud']}), {s['objects']} object model(s) -> {s['out']}")
    return 0
