"""Rigid object bodies for the simulator: convex parts, mass from volume x density, inertia, pose."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from gtg_data.sim.config import DecompConfig
from gtg_data.sim.decompose import Decomposition, decompose

MIN_PART_VOLUME = 1e-9  # m^3; slivers below this are dropped (MuJoCo refuses near-zero-volume meshes)


@dataclass(frozen=True, kw_only=True)
class BodySpec:
    """One free rigid object: parts in its object frame, mass properties, world pose T_world<-obj."""

    object_id: int
    pose: np.ndarray  # (4,4) T_world<-obj
    parts: Decomposition
    mass: float  # kg
    com: np.ndarray  # (3,) centre of mass, object frame
    inertia: np.ndarray  # (3,3) about the centre of mass, object-frame axes
    name: str = ""


def mass_properties(mesh: trimesh.Trimesh, parts: Decomposition, density: float):
    """(mass, com, inertia about com) from the mesh when it is a closed solid, else from its convex parts."""
    if mesh.is_watertight and mesh.volume > 0:
        vol = float(mesh.volume)
        com = np.asarray(mesh.center_mass, np.float64)
        inertia = np.asarray(mesh.moment_inertia, np.float64) * density / float(mesh.density)
        return vol * density, com, inertia
    ms, cs, Is = [], [], []
    for v, f in zip(parts.vertices, parts.faces):
        p = trimesh.Trimesh(v, f, process=False)
        ms.append(float(p.volume) * density)
        cs.append(np.asarray(p.center_mass))
        Is.append(np.asarray(p.moment_inertia) * density / float(p.density))
    m = float(sum(ms))
    com = sum(mi * ci for mi, ci in zip(ms, cs)) / m
    inertia = np.zeros((3, 3))
    for mi, ci, Ii in zip(ms, cs, Is):  # parallel-axis theorem
        d = ci - com
        inertia += Ii + mi * (d @ d * np.eye(3) - np.outer(d, d))
    return m, com, inertia


def body_from_mesh(object_id: int, mesh: trimesh.Trimesh, pose, *, density: float,
                   decomp: DecompConfig = DecompConfig(), name: str = "") -> BodySpec:
    """A BodySpec of `mesh` (object frame, metres) at `pose`, decomposed (cached) and weighed."""
    parts = decompose(mesh, decomp)
    keep = [i for i, (v, f) in enumerate(zip(parts.vertices, parts.faces))
            if trimesh.Trimesh(v, f, process=False).volume > MIN_PART_VOLUME]
    if not keep:
        from gtg_data.errors import GtgDataError

        raise GtgDataError(f"object {object_id}: every convex part has a volume below {MIN_PART_VOLUME} m^3 "
                           "(is the mesh in metres?)")
    parts = Decomposition(vertices=[parts.vertices[i] for i in keep], faces=[parts.faces[i] for i in keep],
                          key=parts.key, method=parts.method, from_cache=parts.from_cache)
    mass, com, inertia = mass_properties(mesh, parts, density)
    return BodySpec(object_id=int(object_id), pose=np.asarray(pose, np.float64).reshape(4, 4), parts=parts,
                    mass=mass, com=com, inertia=inertia, name=name)
