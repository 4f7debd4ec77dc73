"""`gtg-data make-sdf MESH...`: write GraspNet/dex-net `textured.sdf` files for your own object meshes."""

from __future__ import annotations

import time
from pathlib import Path

from gtg_data.cli._help import DefaultsHelpFormatter

# the mesh and SDF code (trimesh, scipy, Open3D) is imported by run(); the parser's defaults are GraspNet's,
# gtg_data.graspnet.sdf.SDF_DIM and SDF_PADDING (checked in tests/test_cli_imports.py)
SDF_DIM_DEFAULT = 100
SDF_PADDING_DEFAULT = 5


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "make-sdf", help="write the signed distance file (textured.sdf) the GraspNet evaluator needs for a mesh",
        description="For each closed triangle mesh (OBJ, PLY, STL, ...) write the SDFGen text file that "
                    "graspnetAPI's evaluator and gtg-data's default contact model read: a DIM^3 grid whose cell "
                    "is the mesh's largest extent / (DIM - 2 PADDING), as dex-net's mesh processor makes "
                    "GraspNet's own files (dim 100, padding 5). The output goes beside the mesh with the suffix "
                    ".sdf (models/XXX/textured.obj -> models/XXX/textured.sdf) unless --out is given "
                    "(a folder for several meshes: STEM.sdf, or PARENT_STEM.sdf when stems repeat). To make "
                    "grasp labels for new objects, use `gtg-data synth --objects DIR --dense-labels`.",
        formatter_class=DefaultsHelpFormatter,
    )
    p.add_argument("meshes", nargs="+", type=Path, metavar="MESH", help="closed triangle mesh file(s)")
    p.add_argument("--dim", type=int, default=SDF_DIM_DEFAULT, help="grid cells per axis")
    p.add_argument("--padding", type=int, default=SDF_PADDING_DEFAULT, help="cells between the mesh's bounding box and "
                   "the grid boundary along its largest extent")
    p.add_argument("--out", type=Path, help="output file (one mesh) or folder (several meshes)")
    p.add_argument("--exact", action="store_true", help="exact signed distance in every cell (slow); default: "
                   "exact within 3 cells of the surface, carried outward beyond")
    p.add_argument("--force", action="store_true", help="overwrite existing .sdf files")
    p.set_defaults(func=run)


def _target(mesh: Path, out: Path | None, many: bool, unique_stems: bool) -> Path:
    if out is None:
        return mesh.with_suffix(".sdf")
    if many or out.is_dir():
        out.mkdir(parents=True, exist_ok=True)
        return out / ((mesh.stem if unique_stems else f"{mesh.parent.name}_{mesh.stem}") + ".sdf")
    return out


def run(args) -> int:
    from gtg_data.graspnet.models import load_mesh
    from gtg_data.graspnet.sdf import read_sdf, sdf_from_mesh, write_sdf
    from gtg_data.progress import progress

    many = len(args.meshes) > 1
    if args.dim <= 2 * max(args.padding, 1):
        raise ValueError(f"--dim {args.dim} must exceed 2 * --padding ({args.padding})")
    unique = len({m.stem for m in args.meshes}) == len(args.meshes)
    targets = [_target(m, args.out, many, unique) for m in args.meshes]
    if len(set(targets)) != len(targets):
        raise ValueError("two meshes would write the same .sdf file; give distinct meshes or no --out")
    clash = [t for t in targets if t.exists() and not args.force]
    if clash:
        raise ValueError(f"{clash[0]} exists; pass --force to overwrite")
    for mesh_path, target in progress(list(zip(args.meshes, targets)), total=len(targets), desc="make-sdf",
                                      unit="mesh"):
        t0 = time.perf_counter()
        mesh = load_mesh(mesh_path)
        if not mesh.is_watertight:
            print(f"warning: {mesh_path} is not watertight; signs of the distances may be wrong")
        grid = sdf_from_mesh(mesh, dim=args.dim, padding=args.padding, exact_band=None if args.exact else 3,
                             source=str(mesh_path))
        write_sdf(target, grid)
        read_sdf(target)  # what the evaluator will read back
        print(f"{target}: {'x'.join(map(str, grid.dims))} cells of {grid.resolution * 1000:.3f} mm "
              f"({time.perf_counter() - t0:.1f} s)")
    return 0
