"""Procedural catalogue of watertight, densely tessellated household-like objects.

Each object id maps deterministically (seed, id) to one family and random sizes, so a model can be built
on demand and is the same whenever it is rebuilt. Family list: FAMILIES. Mugs are built handle-less
("cup"): a handle would need a boolean union (no mesh-boolean engine is installed), and a mesh that
merely overlaps a torus is not a valid closed surface.
"""

from __future__ import annotations

import numpy as np
import trimesh

from gtg_data.errors import GraspNetFormatError
from gtg_data.synth.config import SynthConfig


def _resample_polyline(points: np.ndarray, spacing: float) -> np.ndarray:
    """Insert points so that consecutive profile points are at most `spacing` apart (corners kept)."""
    points = np.asarray(points, np.float64)
    seg = np.diff(points, axis=0)
    n = np.maximum(1, np.ceil(np.linalg.norm(seg, axis=1) / spacing).astype(int))
    parts = [points[i] + seg[i] * (np.arange(n[i])[:, None] / n[i]) for i in range(len(seg))]
    return np.vstack(parts + [points[-1:]])


def _revolve(profile, spacing: float) -> trimesh.Trimesh:
    """Revolve a (radius, z) profile (ends on the axis, or closed) about z, spacing-limited both ways."""
    prof = _resample_polyline(profile, spacing)
    r_max = float(prof[:, 0].max())
    sections = max(24, int(np.ceil(2 * np.pi * r_max / spacing)))
    mesh = trimesh.creation.revolve(prof, sections=sections)
    mesh.merge_vertices()
    if mesh.volume < 0:
        mesh.invert()
    return mesh


def _arc(cx, cz, r, a0, a1, spacing):
    """Points of a circular arc in the (radius, z) plane, about `spacing` apart."""
    n = max(5, int(np.ceil(r * abs(a1 - a0) / spacing)) + 1)
    a = np.linspace(a0, a1, n)
    return np.stack([cx + r * np.cos(a), cz + r * np.sin(a)], axis=1)


def _box(rng, c: SynthConfig):
    ext = rng.uniform(c.min_size, c.max_size, 3)
    m = trimesh.creation.box(ext)
    v, f = trimesh.remesh.subdivide_to_size(m.vertices, m.faces, max_edge=1.2 * c.vertex_spacing)
    return trimesh.Trimesh(v, f)


def _cylinder(rng, c):
    r = rng.uniform(c.min_size / 2, min(0.05, c.max_size / 2))
    h = rng.uniform(max(c.min_size, 0.03), c.max_size)
    return _revolve([[0, 0], [r, 0], [r, h], [0, h]], c.vertex_spacing)


def _capsule(rng, c):
    r = rng.uniform(c.min_size / 2, 0.03)
    h = rng.uniform(2 * r + 0.01, max(2 * r + 0.02, c.max_size))
    prof = np.vstack([_arc(0, r, r, -np.pi / 2, 0, c.vertex_spacing), _arc(0, h - r, r, 0, np.pi / 2, c.vertex_spacing)])
    prof[0, 0] = prof[-1, 0] = 0.0
    return _revolve(prof, c.vertex_spacing)


def _sphere(rng, c):
    r = rng.uniform(c.min_size / 2, min(0.05, c.max_size / 2))
    prof = _arc(0, 0, r, -np.pi / 2, np.pi / 2, c.vertex_spacing)
    prof[0, 0] = prof[-1, 0] = 0.0
    return _revolve(prof, c.vertex_spacing)


def _ellipsoid(rng, c):
    axes = rng.uniform(c.min_size / 2, min(0.06, c.max_size / 2), 3)
    r = float(axes.max())
    prof = _arc(0, 0, r, -np.pi / 2, np.pi / 2, c.vertex_spacing)
    prof[0, 0] = prof[-1, 0] = 0.0
    m = _revolve(prof, c.vertex_spacing)  # sphere of the largest semi-axis, then shrunk per axis
    return trimesh.Trimesh(m.vertices * (axes / r), m.faces)


def _cone(rng, c):
    rb = rng.uniform(0.02, 0.05)
    rt = rng.uniform(0.005, 0.6 * rb)
    h = rng.uniform(0.04, min(0.12, c.max_size))
    return _revolve([[0, 0], [rb, 0], [rt, h], [0, h]], c.vertex_spacing)


def _bottle(rng, c):
    rb = rng.uniform(0.02, 0.04)
    rn = rng.uniform(0.008, min(0.015, 0.6 * rb))
    hb = rng.uniform(0.05, 0.09)
    hs = rng.uniform(0.015, 0.03)
    hn = rng.uniform(0.015, min(0.04, c.max_size - hb - hs))
    return _revolve([[0, 0], [rb, 0], [rb, hb], [rn, hb + hs], [rn, hb + hs + hn], [0, hb + hs + hn]], c.vertex_spacing)


def _bowl(rng, c):
    R = rng.uniform(0.04, 0.075)
    H = rng.uniform(0.03, 0.06)
    t = rng.uniform(0.004, 0.007)
    rb = 0.45 * R
    a = np.linspace(0, 1, 24)
    outer = np.stack([rb + (R - rb) * np.sqrt(a), H * a], axis=1)  # flaring wall
    inner = np.stack([rb + (R - t - rb) * np.sqrt(a[::-1]), t + (H - t) * a[::-1]], axis=1)
    prof = np.vstack([[0, 0], outer, inner, [0, t]])
    return _revolve(prof, c.vertex_spacing)


def _cup(rng, c):
    R = rng.uniform(0.03, 0.05)
    H = rng.uniform(0.06, min(0.12, c.max_size))
    t = rng.uniform(0.004, 0.007)
    return _revolve([[0, 0], [R, 0], [R, H], [R - t, H], [R - t, t], [0, t]], c.vertex_spacing)


def _torus(rng, c):
    R = rng.uniform(0.025, 0.05)
    r = rng.uniform(0.006, min(0.015, 0.5 * R))
    prof = _arc(R, 0, r, -np.pi, np.pi, c.vertex_spacing)
    prof[-1] = prof[0]
    return _revolve(prof, c.vertex_spacing)


def _l_bracket(rng, c):
    a, b = rng.uniform(0.04, 0.12, 2)
    t = rng.uniform(0.008, 0.02)
    w = rng.uniform(0.02, 0.06)
    v2 = np.array([[0, 0], [a, 0], [a, t], [t, t], [t, b], [0, b]])
    f2 = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 4, 5]])
    m = trimesh.creation.extrude_triangulation(v2, f2, w)
    v, f = trimesh.remesh.subdivide_to_size(m.vertices, m.faces, max_edge=1.2 * c.vertex_spacing)
    return trimesh.Trimesh(v, f)


FAMILIES = {
    "box": _box, "cylinder": _cylinder, "capsule": _capsule, "sphere": _sphere, "ellipsoid": _ellipsoid,
    "cone": _cone, "bottle": _bottle, "bowl": _bowl, "cup": _cup, "torus": _torus, "l_bracket": _l_bracket,
}


def _finish(mesh: trimesh.Trimesh, name: str) -> trimesh.Trimesh:
    """Merge, fix orientation, centre at the centre of mass, and check it is a closed solid."""
    mesh.merge_vertices()
    mesh.remove_unreferenced_vertices()
    if mesh.volume < 0:
        mesh.invert()
    if not mesh.is_watertight or not mesh.is_winding_consistent:
        raise GraspNetFormatError(None, f"procedural {name} mesh is not watertight (internal error)")
    mesh.apply_translation(-mesh.center_mass)
    return mesh


def make_model(model_id: int, seed: int, config: SynthConfig) -> tuple[str, trimesh.Trimesh]:
    """(family name, watertight mesh in its object frame) of catalogue model `model_id` for `seed`."""
    names = list(FAMILIES)
    family = names[model_id % len(names)]
    rng = np.random.default_rng([seed, 7919, model_id])
    return family, _finish(FAMILIES[family](rng, config), family)


def densify(mesh: trimesh.Trimesh, spacing: float) -> trimesh.Trimesh:
    """A copy subdivided until no edge is longer than `spacing` (a scanned-model vertex density), outward wound."""
    v, f = trimesh.remesh.subdivide_to_size(mesh.vertices, mesh.faces, max_edge=spacing, max_iter=12)
    dense = trimesh.Trimesh(v, f)
    dense.merge_vertices()
    if dense.volume < 0:
        dense.invert()
    return dense
