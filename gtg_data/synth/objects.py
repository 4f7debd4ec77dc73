"""User object meshes for `synth --objects DIR`: validate the whole folder, fix units, repair what is sound.

Every file is checked before anything is written, and every problem is reported at once (ObjectsError);
with skip_refused the usable objects go on and the refused files are recorded with their reasons.
Per file:
0. The entry itself: a symbolic link must point to a file inside the folder (follow_links allows others);
   a dangling link is refused. Every vertex coordinate must be finite (a NaN vertex is named).
1. Geometry only: vertices are merged by position, so UV and normal seams of textured exports do not
   count as open edges; degenerate (zero-area) and duplicate faces are dropped only where that does not
   open the surface: a mesh is never made worse than it came (a zero-area face that closes a T-junction
   stays), and it is judged and repaired as merged.
2. Units: metres = file units x scale, the scale from objects.toml, else --scale, else --units
   (m, cm, mm; `auto` picks the unit that gives a tabletop size and warns when more than one does).
   A largest extent outside min_extent..max_extent (1-40 cm) is refused with the size and the fix.
3. Repair, only where the result is the object the user meant:
   - open edges: every hole must be a planar, convex loop, filled by a triangle fan (trimesh), together
     adding at most max_fill_fraction of the surface; otherwise refused with the reason;
   - several closed bodies in one file (unions of overlapping convex pieces): merged by a boolean union
     (manifold3d); bodies that stay apart after the union are refused.
4. The result must be a watertight, consistently wound solid of positive volume.
5. Graspable for the evaluator's gripper (warnings, not refusals): its smallest extent fits the jaws'
   opening, its largest is not below twice the fingers' height, its walls are not thinner than
   min_wall; each warning says which --units or objects.toml value would fix it.
`objects.json` (schemas/objects.schema.json) records what was done to each object.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

from gtg_data.errors import GraspNetFormatError, ObjectsError
from gtg_data.formats import OBJECTS
from gtg_data.open3d_import import load_open3d

log = logging.getLogger(__name__)

MESH_SUFFIXES = (".obj", ".ply", ".stl", ".off", ".glb")
UNIT_FACTORS = {"m": 1.0, "cm": 0.01, "mm": 0.001}
UNITS = ("auto", *UNIT_FACTORS)
OBJECTS_TOML = "objects.toml"
OBJECTS_JSON = "objects.json"
OBJECTS_FORMAT_VERSION = OBJECTS.version  # gtg_data/formats.py; 2: "refused" (files left out with --skip-refused)
_TOML_KEYS = {"file", "scale", "name", "units"}


@dataclass(frozen=True, kw_only=True)
class ObjectsConfig:
    """How a folder of user meshes is read. Sizes in metres."""

    units: str = "auto"  # file units: auto | m | cm | mm (objects.toml may set `units` per file)
    scale: float | None = None  # file units -> metres for every file (overrides units; objects.toml overrides it)
    min_extent: float = 0.01  # smallest plausible largest extent of a tabletop object (1 cm)
    max_extent: float = 0.40  # largest plausible largest extent (40 cm; GraspNet's objects are below 30 cm)
    repair: bool = True  # fill sound holes and union overlapping bodies; False refuses every open mesh
    max_fill_fraction: float = 0.35  # filled hole area / mesh surface above which a fill is refused
    hole_planarity: float = 0.02  # max distance of a hole's vertices from its plane / the hole's diameter
    touch_tolerance: float = 0.0005  # pieces of one file closer than this (m) touch (convex decompositions)
    skip_refused: bool = False  # go on with the usable objects; refused files are recorded in objects.json
    follow_links: bool = False  # accept symbolic links to files outside the folder
    # graspable ranges for the evaluator's gripper (warnings): None takes them from the gripper / labels
    grasp_opening: float | None = None  # widest jaw opening (None: LabelConfig.max_width, 0.1 m)
    finger_height: float | None = None  # fingers' height (None: the evaluator gripper's inner z span, 0.02 m)
    min_wall: float = 0.005  # thinner walls (m) are blurred by depth noise (mm) and the SDF, unlike GraspNet's

    def __post_init__(self):
        if self.units not in UNITS:
            raise ValueError(f"units must be one of {UNITS}, got {self.units!r}")
        if self.scale is not None and not (np.isfinite(self.scale) and self.scale > 0):
            raise ValueError(f"scale must be a positive number, got {self.scale}")
        if not 0 < self.min_extent < self.max_extent:
            raise ValueError(f"need 0 < min_extent < max_extent, got {self.min_extent}, {self.max_extent}")
        for k in ("grasp_opening", "finger_height", "min_wall"):
            v = getattr(self, k)
            if v is not None and not (np.isfinite(v) and v > 0):
                raise ValueError(f"ObjectsConfig.{k} must be a positive number, got {v}")

    def graspable_ranges(self) -> tuple[float, float, float]:
        """(jaw opening, finger height, min wall thickness) in metres, the evaluator's where not set."""
        opening, height = self.grasp_opening, self.finger_height
        if opening is None:
            from gtg_data.labels.config import LabelConfig

            opening = float(LabelConfig().max_width or 0.1)
        if height is None:
            from gtg_data.labels.gripper import load_gripper

            b = load_gripper("evaluator").inner.bounds([opening], [0.02], [0.02])[0]
            height = float(b[5] - b[4])
        return opening, height, float(self.min_wall)


@dataclass
class ObjectSpec:
    """One file's settings: from objects.toml where it has an entry, else the folder's defaults."""

    file: str
    name: str
    scale: float | None = None
    units: str | None = None


@dataclass
class UserObject:
    """A validated user object: a watertight mesh in metres (its own frame) and what was done to it."""

    name: str
    file: str
    mesh: trimesh.Trimesh = field(repr=False)
    scale: float
    units: str  # how the scale was chosen: "m", "cm (auto)", "scale 0.02 (objects.toml)", ...
    watertight: bool  # as given, judged on position-merged geometry
    repaired: str | None  # what repair made it a closed solid, None if nothing was needed
    source_faces: int
    warnings: list[str] = field(default_factory=list)
    wall: float | None = None  # median wall thickness (m), rays from the surface inwards

    def record(self, obj_id: int) -> dict:
        """Its objects.json entry."""
        m = self.mesh
        return {"id": int(obj_id), "name": self.name, "file": self.file, "scale": float(self.scale),
                "units": self.units, "watertight": bool(self.watertight), "repaired": self.repaired,
                "extents": [round(float(x), 6) for x in m.extents], "volume": float(m.volume),
                "faces": int(len(m.faces)), "source_faces": int(self.source_faces), "warnings": list(self.warnings),
                "wall": None if self.wall is None else round(float(self.wall), 6)}


def list_mesh_files(folder: Path) -> list[Path]:
    """Mesh entries of the folder in sorted name order: files and symbolic links (dangling ones too, so that
    they are reported) with a mesh suffix; other files, e.g. textures, are ignored."""
    return sorted(p for p in Path(folder).iterdir()
                  if p.suffix.lower() in MESH_SUFFIXES and (p.is_symlink() or p.is_file()))


def link_problem(path: Path, folder: Path, config: ObjectsConfig) -> str | None:
    """Why a mesh entry that is a symbolic link is refused (dangling, or pointing outside the folder without
    follow_links), else None."""
    if not path.is_symlink():
        return None
    target = path.readlink()
    resolved = path.resolve()
    if not resolved.exists():
        return f"dangling symbolic link (to {target}, which does not exist)"
    if not resolved.is_file():
        return f"symbolic link to {target}, which is not a file"
    if not config.follow_links and not resolved.is_relative_to(Path(folder).resolve()):
        return (f"symbolic link to {resolved}, outside the objects folder; copy the file into the folder, or "
                "allow links out of it (--follow-links)")
    return None


def read_objects_toml(folder: Path, files: list[Path]) -> tuple[dict[str, ObjectSpec], list[str]]:
    """{file name: ObjectSpec} of objects.toml ([[object]] tables with file, scale, name, units) and problems."""
    from gtg_data.config import load_toml

    path = folder / OBJECTS_TOML
    if not path.is_file():
        return {}, []
    try:
        doc = load_toml(path)
    except Exception as exc:  # a syntax error names the line
        return {}, [f"{OBJECTS_TOML}: not valid TOML: {exc}"]
    problems, specs = [], {}
    unknown_top = sorted(set(doc) - {"object"})
    if unknown_top:
        problems.append(f"{OBJECTS_TOML}: unknown key(s) {unknown_top}; per-object settings go in [[object]] tables")
    names = {p.name for p in files}
    for i, entry in enumerate(doc.get("object", [])):
        where = f"{OBJECTS_TOML} [[object]] #{i + 1}"
        if not isinstance(entry, dict):
            problems.append(f"{where}: not a table")
            continue
        bad = sorted(set(entry) - _TOML_KEYS)
        if bad:
            problems.append(f"{where}: unknown key(s) {bad}; known: {sorted(_TOML_KEYS)}")
        f = entry.get("file")
        if not isinstance(f, str):
            problems.append(f"{where}: needs file = \"NAME\" (a mesh file of the folder)")
            continue
        if f not in names:
            problems.append(f"{where}: file {f!r} is not a mesh file of the folder ({', '.join(MESH_SUFFIXES)})")
            continue
        if f in specs:
            problems.append(f"{where}: file {f!r} has more than one entry")
            continue
        scale = entry.get("scale")
        if scale is not None and not (isinstance(scale, (int, float)) and np.isfinite(scale) and scale > 0):
            problems.append(f"{where} ({f}): scale must be a positive number, got {scale!r}")
            scale = None
        units = entry.get("units")
        if units is not None and units not in UNITS:
            problems.append(f"{where} ({f}): units must be one of {UNITS}, got {units!r}")
            units = None
        name = entry.get("name", Path(f).stem)
        if not isinstance(name, str) or not name.strip() or any(c in name for c in "/\\<>&\"'"):
            problems.append(f"{where} ({f}): name must be a plain non-empty string, got {name!r}")
            name = Path(f).stem
        specs[f] = ObjectSpec(f, name, None if scale is None else float(scale), units)
    return specs, problems


def _bad_edges(m: trimesh.Trimesh) -> int:
    """Edges not shared by exactly two faces (open or non-manifold)."""
    if len(m.faces) == 0:
        return 0
    counts = np.unique(trimesh.grouping.hashable_rows(m.edges_sorted), return_counts=True)[1]
    return int((counts != 2).sum())


def _clean(vertices, faces) -> trimesh.Trimesh:
    """Triangle geometry with vertices merged by position (UV and normal seams ignored); degenerate
    (zero-area) and duplicate faces dropped, each step only where it does not add open or non-manifold
    edges. A zero-area face can close a T-junction (a vertex lying on a neighbour's edge), as in many STL
    exports: dropping it would open a watertight mesh."""
    m = trimesh.Trimesh(np.asarray(vertices, np.float64), np.asarray(faces), process=False)
    m.merge_vertices(merge_tex=True, merge_norm=True)
    for keep in (m.nondegenerate_faces, m.unique_faces):
        mask = keep()
        if isinstance(mask, np.ndarray) and mask.dtype != bool:
            full = np.zeros(len(m.faces), bool)
            full[mask] = True
            mask = full
        if mask.all() or not mask.any():
            continue
        trial = m.copy()
        trial.update_faces(mask)
        if _bad_edges(trial) <= _bad_edges(m):
            m = trial
    m.remove_unreferenced_vertices()
    return m


def _geometry(path: Path) -> tuple[trimesh.Trimesh, list[trimesh.Trimesh], int]:
    """(position-merged geometry, its separately stored closed shells, face count of the file).

    The shells are the file's own vertex-connected pieces (before merging by position) when there are
    several and each is closed by itself, as in convex decompositions; else the list is empty."""
    from gtg_data.graspnet.models import load_mesh

    raw = load_mesh(path, process=False)
    if len(raw.faces) == 0:
        raise GraspNetFormatError(path, "file holds no triangles")
    faces = np.asarray(raw.faces)
    v = np.asarray(raw.vertices, np.float64)
    bad = ~np.isfinite(v).all(axis=1)
    if bad.any():
        kinds = [k for k, hit in (("NaN", np.isnan(v[bad]).any()), ("infinite", np.isinf(v[bad]).any())) if hit]
        first = ", ".join(str(i) for i in np.flatnonzero(bad)[:5]) + (" ..." if bad.sum() > 5 else "")
        raise GraspNetFormatError(path, f"{int(bad.sum())} vertex(es) with {' or '.join(kinds)} coordinates "
                                        f"(vertex {first}, counting from 0): fix or remove them in the file")
    m = _clean(raw.vertices, faces)
    if len(m.faces) == 0 or float(m.area) <= 0:
        raise GraspNetFormatError(path, "every triangle is degenerate")
    comps = trimesh.graph.connected_component_labels(raw.edges_sorted, node_count=len(raw.vertices))
    face_comp = comps[faces[:, 0]]
    shells = []
    if len(np.unique(face_comp)) > 1 and _pieces_closed(raw.vertices, faces, face_comp):
        shells = [_clean(raw.vertices, faces[face_comp == c]) for c in np.unique(face_comp)]
    return m, shells, len(faces)


def _pieces_closed(vertices, faces, face_comp) -> bool:
    """Is every vertex-connected piece of the file closed once its vertices are merged by position? Each
    (piece, merged edge) must occur exactly twice. Vectorised: a triangle soup (STL) answers at once."""
    _, pos = np.unique(np.round(np.asarray(vertices, np.float64), 8), axis=0, return_inverse=True)
    f = pos.reshape(-1)[faces]
    e = np.sort(np.stack([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]], axis=1).reshape(-1, 2), axis=1)
    keys = np.column_stack([np.repeat(face_comp, 3), e])
    _, counts = np.unique(keys, axis=0, return_counts=True)
    return bool((counts == 2).all())


def choose_scale(extent: float, spec: ObjectSpec, config: ObjectsConfig) -> tuple[float, str, list[str]]:
    """(file units -> metres, how it was chosen, warnings) for a file whose largest extent is `extent`."""
    if spec.scale is not None:
        return spec.scale, f"scale {spec.scale:g} (objects.toml)", []
    units = spec.units or config.units
    if spec.units is None and config.scale is not None:
        return float(config.scale), f"scale {config.scale:g} (--scale)", []
    if units != "auto":
        return UNIT_FACTORS[units], units + (" (objects.toml)" if spec.units else ""), []
    fits = [u for u, f in UNIT_FACTORS.items() if config.min_extent <= extent * f <= config.max_extent]
    if not fits:
        return 1.0, "m (auto: no unit fits)", []
    if len(fits) == 1:  # an odd size for the gripper is warned by graspable_warnings
        return UNIT_FACTORS[fits[0]], f"{fits[0]} (auto)", []
    # several units give a tabletop size: the one nearest (in log size) to 8 cm, with a warning
    u = min(fits, key=lambda k: abs(np.log(extent * UNIT_FACTORS[k] / 0.08)))
    alts = ", ".join(f"{extent * UNIT_FACTORS[k] * 100:.3g} cm as {k}" for k in fits if k != u)
    return UNIT_FACTORS[u], f"{u} (auto)", [
        f"units ambiguous: largest extent {extent:.4g} file units is {extent * UNIT_FACTORS[u] * 100:.3g} cm as {u} "
        f"(chosen) or {alts}; set --units or a scale in {OBJECTS_TOML}"]


def wall_thickness(mesh: trimesh.Trimesh, samples: int = 400) -> float | None:
    """Median wall thickness (m) of a closed mesh: rays from seeded surface samples inwards (against the
    outward face normal) to the opposite surface (Open3D ray casting). None when no ray finds one."""
    o3d = load_open3d()

    pts, fidx = trimesh.sample.sample_surface(mesh, samples, seed=0)
    n = mesh.face_normals[fidx]
    eps = 1e-7 * max(float(mesh.extents.max()), 1e-9)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(np.asarray(mesh.vertices, np.float32)),
                        o3d.core.Tensor(np.asarray(mesh.faces, np.uint32)))
    rays = np.hstack([pts - eps * n, -n]).astype(np.float32)
    t = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy().astype(np.float64)
    t = t[np.isfinite(t)]
    return float(np.median(t)) + eps if len(t) else None


def _fix_hint(lo: float, hi: float, scale: float, extents_m: np.ndarray) -> str:
    """Which --units / objects.toml value brings the scale into [lo, hi] (the scales that make it graspable)."""
    if lo > hi:
        return "no scale fits the gripper in every direction (its proportions): check the file"

    def dims(s):
        return " x ".join(f"{x * s / scale * 100:.3g}" for x in extents_m) + " cm"

    units = [u for u, f in UNIT_FACTORS.items() if lo <= f <= hi and f != scale]
    if units:
        u = units[0]
        return f"as {u} it would be {dims(UNIT_FACTORS[u])}: --units {u}, or units = \"{u}\" for it in {OBJECTS_TOML}"
    if lo <= scale <= hi:  # only the walls or the proportions are odd at this size
        return "no other units fit better; check the model"
    target = float(f"{np.sqrt(lo * hi):.2g}")
    return f"scale = {target:g} for it in {OBJECTS_TOML} would make it {dims(target)}"


def graspable_warnings(mesh: trimesh.Trimesh, scale: float, *, how: str, wall: float | None,
                       config: ObjectsConfig) -> list[str]:
    """Warnings for a size the evaluator's gripper cannot grasp well (mesh in metres, after `scale`): the
    smallest extent wider than the jaws open, the largest below twice the fingers' height, walls thinner
    than min_wall. Each says which --units or objects.toml value would make it graspable."""
    opening, height, min_wall = config.graspable_ranges()
    ext = np.sort(np.asarray(mesh.extents, np.float64))
    dims = " x ".join(f"{x * 100:.3g}" for x in mesh.extents) + " cm"
    problems = []
    if ext[0] > opening:
        problems.append(f"its smallest extent {ext[0] * 100:.3g} cm is wider than the evaluator gripper opens "
                        f"({opening * 100:.3g} cm): no grasp closes on it")
    if ext[2] < 2 * height:
        problems.append(f"its largest extent {ext[2] * 100:.3g} cm is under twice the evaluator gripper's finger "
                        f"height ({2 * height * 100:.3g} cm): few grasps fit it")
    if wall is not None and wall < min_wall:
        problems.append(f"its walls are about {wall * 1000:.2g} mm thick, thinner than {min_wall * 1000:g} mm: "
                        "depth noise and the SDF blur them")
    if not problems:
        return []
    # the file-unit -> metre factors that would pass every check (all sizes scale with it)
    f = 1.0 / scale
    lo = max(2 * height / ext[2], (min_wall / wall) if wall else 0.0, config.min_extent / ext[2]) / f
    hi = min(opening / ext[0], config.max_extent / ext[2]) / f
    hint = _fix_hint(lo, hi, scale, np.asarray(mesh.extents, np.float64))
    if len(problems) == 1 and wall is not None and wall < min_wall:
        hint += " (if the walls are meant to be thin, e.g. a cup, ignore this)"
    return [f"odd size for grasping ({dims}, units {how}): " + "; ".join(problems) + "; " + hint]


def _boundary_loops(mesh: trimesh.Trimesh) -> list[np.ndarray] | str:
    """Vertex loops of the open edges, or a reason why they do not form simple loops."""
    import networkx as nx

    groups = trimesh.grouping.group_rows(mesh.edges_sorted, require_count=1)
    edges = mesh.edges_sorted[groups]
    deg = np.bincount(edges.ravel(), minlength=len(mesh.vertices))
    if (deg[deg > 0] != 2).any():
        return f"{int((deg > 2).sum())} vertices where holes touch (not simple loops)"
    g = nx.from_edgelist(edges.tolist())
    loops = []
    for comp in nx.connected_components(g):
        cyc = [u for u, _ in nx.find_cycle(g.subgraph(comp))]
        if len(cyc) != len(comp):
            return "open edges that do not close into loops"
        loops.append(np.asarray(cyc, np.int64))
    return loops


def _hole_problem(mesh: trimesh.Trimesh, loop: np.ndarray, config: ObjectsConfig) -> tuple[str | None, float]:
    """(why a fan fill of this hole would not be sound or None, hole area)."""
    p = mesh.vertices[loop]
    c = p.mean(axis=0)
    _, s, vt = np.linalg.svd(p - c, full_matrices=False)
    normal = vt[2]
    diameter = float(np.ptp(p @ vt[0])) or 1e-12
    off = float(np.abs((p - c) @ normal).max())
    if off > config.hole_planarity * diameter:
        return (f"a hole of {len(loop)} edges is not planar ({off * 1000:.3g} mm out of its plane, "
                f"{diameter * 1000:.3g} mm wide)"), 0.0
    uv = np.stack([(p - c) @ vt[0], (p - c) @ vt[1]], axis=1)
    d0 = np.roll(uv, -1, axis=0) - uv
    cross = d0[:, 0] * np.roll(d0, -1, axis=0)[:, 1] - d0[:, 1] * np.roll(d0, -1, axis=0)[:, 0]
    tol = 1e-9 * diameter ** 2
    if (cross > tol).any() and (cross < -tol).any():
        return f"a hole of {len(loop)} edges is not convex (a fan fill would fold)", 0.0
    area = 0.5 * abs(float(np.sum(uv[:, 0] * np.roll(uv[:, 1], -1) - np.roll(uv[:, 0], -1) * uv[:, 1])))
    return None, area


def fill_holes(mesh: trimesh.Trimesh, config: ObjectsConfig) -> tuple[trimesh.Trimesh | None, str]:
    """(closed mesh, what was done) or (None, why not): planar convex holes filled by trimesh's fan fill."""
    counts = np.unique(trimesh.grouping.hashable_rows(mesh.edges_sorted), return_counts=True)[1]
    if (counts > 2).any():
        return None, f"{int((counts > 2).sum())} edges are shared by more than two faces (non-manifold)"
    loops = _boundary_loops(mesh)
    if isinstance(loops, str):
        return None, loops
    area = 0.0
    for loop in loops:
        why, a = _hole_problem(mesh, loop, config)
        if why:
            return None, why
        area += a
    frac = area / max(float(mesh.area), 1e-12)
    if frac > config.max_fill_fraction:
        return None, (f"its {len(loops)} hole(s) would add {frac:.0%} of its surface (more than "
                      f"{config.max_fill_fraction:.0%}): an open shell, not a solid with holes")
    out = mesh.copy()
    trimesh.repair.fill_holes(out, use_fan=True)
    if not out.is_watertight:
        return None, "hole filling did not close it"
    return out, f"filled {len(loops)} planar hole(s), {frac:.1%} of the surface (trimesh fan fill)"


def _gap(a: trimesh.Trimesh, b: trimesh.Trimesh, samples: int = 2000) -> float:
    """Approximate closest distance between two surfaces (dense surface samples, KD-tree)."""
    from scipy.spatial import cKDTree

    pa = np.vstack([a.vertices, trimesh.sample.sample_surface(a, samples, seed=0)[0]])
    pb = np.vstack([b.vertices, trimesh.sample.sample_surface(b, samples, seed=0)[0]])
    return float(cKDTree(pb).query(pa)[0].min())


def _touching(groups: list[trimesh.Trimesh], tol: float) -> tuple[bool, float]:
    """(are the pieces connected through gaps <= tol, the largest gap that had to be bridged or the
    smallest gap to an unreached piece)."""
    n = len(groups)
    lo = np.array([g.bounds[0] for g in groups])
    hi = np.array([g.bounds[1] for g in groups])
    reached, frontier, widest = {0}, [0], 0.0
    while frontier:
        i = frontier.pop()
        for j in range(n):
            if j in reached or (np.maximum(lo[j] - hi[i], lo[i] - hi[j]) > tol).any():
                continue
            gap = _gap(groups[i], groups[j])
            if gap <= tol:
                reached.add(j)
                frontier.append(j)
                widest = max(widest, gap)
    if len(reached) == n:
        return True, widest
    rest = [j for j in range(n) if j not in reached]
    return False, min(_gap(groups[i], groups[j]) for i in reached for j in rest)


def union_bodies(bodies: list[trimesh.Trimesh], config: ObjectsConfig) -> tuple[trimesh.Trimesh | None, str]:
    """(one closed object, what was done) or (None, why not): overlapping closed bodies merged by a boolean
    union (manifold3d). Pieces that only touch (gaps <= touch_tolerance, as in convex decompositions) are
    kept together as one rigid object of several closed shells; pieces farther apart are refused."""
    try:
        import manifold3d  # noqa: F401
    except ImportError:
        return None, f"holds {len(bodies)} separate bodies; merging them needs manifold3d (pip install manifold3d)"
    bodies = [b.copy() for b in bodies]
    for b in bodies:
        if b.volume < 0:
            b.invert()
    try:
        merged = trimesh.boolean.union(bodies, engine="manifold")
    except Exception as exc:
        return None, f"holds {len(bodies)} separate bodies and their union failed: {exc}"
    merged.merge_vertices()
    groups = merged.split(only_watertight=False)
    what = f"union of {len(bodies)} overlapping bodies (manifold3d)"
    if len(groups) > 1:
        groups = sorted(groups, key=lambda g: -g.volume)
        ok, gap = _touching(groups, config.touch_tolerance)
        if not ok:
            return None, (f"holds {len(bodies)} bodies that form {len(groups)} separate pieces, one about "
                          f"{gap * 1000:.2g} mm from the others (more than {config.touch_tolerance * 1000:g} mm): "
                          "one file must be one solid object")
        merged = trimesh.util.concatenate(groups)
        what += f"; its {len(groups)} pieces touch (gaps <= {gap * 1000:.2g} mm) and are kept as one rigid object"
    return merged, what


def load_object(path: Path, spec: ObjectSpec, config: ObjectsConfig) -> UserObject:
    """One validated object; GraspNetFormatError naming the file and the reason when it is refused."""
    mesh, shells, source_faces = _geometry(path)
    extent = float(mesh.extents.max())
    scale, how, warnings = choose_scale(extent, spec, config)
    size = extent * scale
    if not config.min_extent <= size <= config.max_extent:
        span = f"{config.min_extent * 100:g}-{config.max_extent * 100:g} cm"
        fix = f"set --units or --scale, or scale = ... for it in {OBJECTS_TOML} (metres = file units x scale)"
        if how.startswith("m (auto"):
            sizes = ", ".join(f"{extent * f * 100:.3g} cm as {u}" for u, f in UNIT_FACTORS.items())
            what = f"largest extent {extent:.4g} file units ({sizes}) fits no unit for a tabletop object ({span})"
        else:
            what = (f"largest extent {size * 100:.3g} cm (units {how}) is implausible for a tabletop object "
                    f"({span})")
        raise GraspNetFormatError(path, f"{what}: {fix}")
    mesh.apply_scale(scale)
    for sh in shells:
        sh.apply_scale(scale)
    watertight = bool(mesh.is_watertight)
    repairs = []
    if (shells or not watertight or len(mesh.split(only_watertight=False)) > 1) and not config.repair:
        why = "not watertight (open edges after merging vertices by position)" if not watertight else \
            "made of several closed bodies"
        raise GraspNetFormatError(path, f"mesh is {why} and repair is off")
    if shells:  # separately stored closed pieces (a convex decomposition): their union
        watertight = True  # each piece is closed by itself
        mesh, what = union_bodies(shells, config)
        if mesh is None:
            raise GraspNetFormatError(path, what)
        repairs.append(what)
    else:
        if not watertight:
            mesh, what = fill_holes(mesh, config)
            if mesh is None:
                raise GraspNetFormatError(path, f"mesh is not watertight and cannot be repaired soundly: {what}")
            repairs.append(what)
        bodies = mesh.split(only_watertight=False)
        if len(bodies) > 1:
            mesh, what = union_bodies(bodies, config)
            if mesh is None:
                raise GraspNetFormatError(path, what)
            repairs.append(what)
    trimesh.repair.fix_winding(mesh)
    if mesh.volume < 0:
        mesh.invert()
    if not (mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0):
        raise GraspNetFormatError(path, "mesh is not a consistently wound closed solid after repair")
    wall = wall_thickness(mesh)
    warnings = warnings + graspable_warnings(mesh, scale, how=how, wall=wall, config=config)
    return UserObject(spec.name, path.name, mesh, scale, how, watertight, "; ".join(repairs) or None,
                      source_faces, warnings, wall)


def inspect_objects(folder, config: ObjectsConfig | None = None):
    """Check every mesh of `folder` (sorted name order = ids 0..M-1) and objects.toml without raising for a
    refused file. Returns (accepted UserObjects, problems "file: reason", rows (file, status, detail)) with
    status accepted | repaired | refused."""
    config = config or ObjectsConfig()
    folder = Path(folder)
    if not folder.is_dir():
        raise GraspNetFormatError(folder, "objects folder not found")
    files = list_mesh_files(folder)
    if not files:
        raise GraspNetFormatError(folder, f"no mesh files ({', '.join(MESH_SUFFIXES)}) in the objects folder")
    specs, problems = read_objects_toml(folder, files)
    objects, rows = [], []
    for path in files:
        spec = specs.get(path.name, ObjectSpec(path.name, path.stem))
        try:
            why = link_problem(path, folder, config)
            if why:
                raise GraspNetFormatError(path, why)
            o = load_object(path, spec, config)
        except GraspNetFormatError as exc:
            problems.append(f"{path.name}: {exc.problem}")
            rows.append((path.name, "refused", exc.problem))
            continue
        objects.append(o)
        detail = f"{o.units}, {' x '.join(f'{x * 100:.3g}' for x in o.mesh.extents)} cm"
        if o.repaired:
            detail += f"; {o.repaired}"
        detail += "".join(f"; warning: {w}" for w in o.warnings)
        rows.append((path.name, "repaired" if o.repaired else "accepted", detail))
    seen: dict[str, str] = {}
    for o in objects:
        if o.name in seen:
            problems.append(f"{o.file}: name {o.name!r} is also the name of {seen[o.name]}; set name in {OBJECTS_TOML}")
        seen.setdefault(o.name, o.file)
    return objects, problems, rows


def load_objects(folder, config: ObjectsConfig | None = None) -> tuple[list[UserObject], list[dict]]:
    """(usable objects, refused files [{"file", "reason"}]) of `folder`, ids 0..M-1 in sorted name order.
    ObjectsError listing every problem at once, unless config.skip_refused: then refused files are left
    out (problems that are not one file's, e.g. in objects.toml or clashing names, still raise, as does a
    folder with no usable object). Warnings are logged once; repairs at debug level (the CLI prints them)."""
    config = config or ObjectsConfig()
    objects, problems, rows = inspect_objects(folder, config)
    refused = [{"file": name, "reason": detail} for name, status, detail in rows if status == "refused"]
    file_problems = {f"{r['file']}: {r['reason']}" for r in refused}
    other = [p for p in problems if p not in file_problems]
    if problems and (not config.skip_refused or other or not objects):
        if config.skip_refused and not objects and not other:
            problems = problems + ["no usable object is left (--skip-refused needs at least one)"]
        raise ObjectsError(folder, len(rows), problems)
    for o in objects:
        for w in o.warnings:
            log.warning("%s: %s", o.file, w)
        if o.repaired:
            log.debug("%s: repaired: %s", o.file, o.repaired)
    for r in refused:
        log.warning("%s: refused and left out (--skip-refused): %s", r["file"], r["reason"])
    return objects, refused


def ingest_objects(folder, config: ObjectsConfig | None = None) -> list[UserObject]:
    """Validate every mesh of `folder` (ids 0..M-1 in sorted name order); ObjectsError listing every problem
    at once (see load_objects, which also returns the files skip_refused left out)."""
    return load_objects(folder, config)[0]


def summary(objects: list[UserObject], refused: list[dict] = ()) -> str:
    """One line: how many accepted as given, repaired (and how), refused and left out."""
    rep = [o for o in objects if o.repaired]
    s = f"{len(objects)} object(s): {len(objects) - len(rep)} accepted as given, {len(rep)} repaired"
    if rep:
        s += " (" + "; ".join(f"{o.file}: {o.repaired}" for o in rep) + ")"
    if refused:
        s += f"; {len(refused)} refused and left out (" + ", ".join(r["file"] for r in refused) + ")"
    return s


def objects_document(objects: list[UserObject], folder, refused: list[dict] = ()) -> dict:
    return {"format_version": OBJECTS_FORMAT_VERSION, "source_folder": Path(folder).name,
            "objects": [o.record(i) for i, o in enumerate(objects)],
            "refused": [{"file": r["file"], "reason": r["reason"]} for r in refused]}


def write_objects_json(models_dir: Path, objects: list[UserObject], *, folder, refused: list[dict] = ()) -> Path:
    """models/objects.json (atomic). An existing one must describe the same files and scales (the ids of
    the models already written depend on it)."""
    models_dir = Path(models_dir)
    path = models_dir / OBJECTS_JSON
    doc = objects_document(objects, folder, refused)
    check_objects_json(models_dir, doc)
    models_dir.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(doc, indent=1))
    tmp.replace(path)
    return path


def check_objects_json(models_dir: Path, doc: dict) -> None:
    """Refuse to add scenes of another object set to a root whose models/ came from a different one."""
    path = Path(models_dir) / OBJECTS_JSON
    if not path.is_file():
        if Path(models_dir).is_dir() and any(Path(models_dir).iterdir()):
            raise GraspNetFormatError(path.parent, "already holds models not made from an objects folder; "
                                                   "write the user objects to a new root")
        return
    try:
        old = json.loads(path.read_text())
        key_old = [(o["file"], round(o["scale"], 12)) for o in old["objects"]]
    except (ValueError, KeyError, TypeError) as exc:
        raise GraspNetFormatError(path, f"unreadable: {exc}") from exc
    key_new = [(o["file"], round(o["scale"], 12)) for o in doc["objects"]]
    if key_old != key_new:
        raise GraspNetFormatError(path, "this root's models come from another objects folder or other scales; "
                                        "write to a new root")
