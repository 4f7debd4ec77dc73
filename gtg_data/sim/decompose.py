"""Convex decomposition of object meshes for MuJoCo (whose mesh collisions use each mesh's convex hull).

A mesh that is nearly convex (volume / hull volume >= convex_ratio) is its own hull; any other is split
by CoACD (PyPI `coacd`). Results are cached on disk by a content hash of the mesh and the decomposition
parameters, so each model is decomposed once. The cache lives in `DecompConfig.cache_dir` (default
outside every input root, see `default_cache_dir`): input roots are never written into.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from gtg_data.config import to_dict
from gtg_data.errors import GtgDataError
from gtg_data.formats import DECOMPOSITION_CACHE
from gtg_data.sim.config import DecompConfig

log = logging.getLogger(__name__)

CACHE_FORMAT = DECOMPOSITION_CACHE.version  # bump (gtg_data/formats.py) when the cached arrays change meaning


@dataclass(frozen=True, kw_only=True)
class Decomposition:
    """Convex parts of one mesh (object frame): lists of (V,3) float64 vertices and (F,3) int32 faces."""

    vertices: list[np.ndarray]
    faces: list[np.ndarray]
    key: str  # content hash (mesh + parameters)
    method: str  # "hull" (nearly convex) or "coacd"
    from_cache: bool = False

    def __len__(self) -> int:
        return len(self.vertices)

    @property
    def volume(self) -> float:
        """Sum of the part volumes (overlaps counted twice; CoACD parts barely overlap)."""
        return float(sum(trimesh.Trimesh(v, f, process=False).volume for v, f in zip(self.vertices, self.faces)))


def mesh_key(mesh: trimesh.Trimesh, config: DecompConfig) -> str:
    """sha256 of the mesh's vertices and faces and of the decomposition parameters (not the cache path)."""
    h = hashlib.sha256()
    h.update(DECOMPOSITION_CACHE.tag.encode())  # "gtg-sim-decomp/1"
    h.update(np.ascontiguousarray(mesh.vertices, np.float64).tobytes())
    h.update(np.ascontiguousarray(mesh.faces, np.int64).tobytes())
    params = {k: v for k, v in to_dict(config).items() if k != "cache_dir"}
    h.update(json.dumps(params, sort_keys=True).encode())
    return h.hexdigest()


def _hull(vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    hull = trimesh.convex.convex_hull(np.asarray(vertices, np.float64))
    return np.asarray(hull.vertices, np.float64), np.asarray(hull.faces, np.int32)


def _is_nearly_convex(mesh: trimesh.Trimesh, ratio: float) -> bool:
    if not mesh.is_watertight:
        return False
    hull_volume = float(mesh.convex_hull.volume)
    return hull_volume > 0 and float(abs(mesh.volume)) / hull_volume >= ratio


def _run_coacd(mesh: trimesh.Trimesh, config: DecompConfig) -> list[tuple[np.ndarray, np.ndarray]]:
    try:
        import coacd
    except ImportError as exc:  # pragma: no cover - coacd is a dependency of the sim extra
        raise GtgDataError("convex decomposition needs the package 'coacd' (pip install coacd)") from exc
    coacd.set_log_level("error")
    parts = coacd.run_coacd(
        coacd.Mesh(np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int32)),
        threshold=config.threshold, max_convex_hull=config.max_convex_hull,
        preprocess_mode=config.preprocess_mode, resolution=config.resolution,
        preprocess_resolution=config.preprocess_resolution, mcts_iterations=config.mcts_iterations,
        mcts_nodes=config.mcts_nodes,
        max_ch_vertex=config.max_ch_vertex, seed=config.seed,
    )
    out = []
    for v, _f in parts:
        v = np.asarray(v, np.float64)
        if len(v) >= 4 and np.linalg.matrix_rank(v - v.mean(axis=0), tol=1e-6) == 3:
            out.append(_hull(v))  # re-hull: consistent outward faces, no interior points
    return out


def _load(path: Path, key: str) -> Decomposition | None:
    try:
        with np.load(path, allow_pickle=False) as z:
            if int(z["format"]) != CACHE_FORMAT:
                return None
            v, f = z["vertices"], z["faces"]
            vp, fp = z["vert_ptr"], z["face_ptr"]
            method = "coacd" if int(z["method"]) == 1 else "hull"
    except (OSError, KeyError, ValueError) as exc:
        log.warning("ignoring unreadable decomposition cache %s (%s)", path, exc)
        return None
    verts = [v[vp[i]:vp[i + 1]] for i in range(len(vp) - 1)]
    faces = [f[fp[i]:fp[i + 1]] for i in range(len(fp) - 1)]
    return Decomposition(vertices=verts, faces=faces, key=key, method=method, from_cache=True)


def _save(path: Path, d: Decomposition) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.stem}.{os.getpid()}.tmp.npz")
    np.savez(tmp, format=np.int64(CACHE_FORMAT), method=np.int64(1 if d.method == "coacd" else 0),
             vertices=np.concatenate(d.vertices), faces=np.concatenate(d.faces),
             vert_ptr=np.cumsum([0] + [len(v) for v in d.vertices]),
             face_ptr=np.cumsum([0] + [len(f) for f in d.faces]))
    # atomic, with a per-process temporary name (not gtg_data.files.atomic_path): workers decomposing the same
    # model at once must neither read half a file nor write into each other's temporary file
    os.replace(tmp, path)


def decompose(mesh: trimesh.Trimesh, config: DecompConfig = DecompConfig()) -> Decomposition:
    """Convex parts of `mesh` (object frame), from the cache when this mesh was decomposed before."""
    if len(mesh.faces) == 0:
        raise GtgDataError("cannot decompose a mesh without faces")
    key = mesh_key(mesh, config)
    cache = config.resolved_cache_dir()
    path = None if cache is None else cache / f"{key}.npz"
    if path is not None and path.is_file():
        hit = _load(path, key)
        if hit is not None:
            return hit
    if config.method == "hull" or _is_nearly_convex(mesh, config.convex_ratio):
        v, f = _hull(mesh.vertices)
        d = Decomposition(vertices=[v], faces=[f], key=key, method="hull")
    else:
        parts = _run_coacd(mesh, config)
        if not parts:  # degenerate result: fall back to the hull rather than losing the object
            log.warning("CoACD returned no usable part; using the convex hull")
            parts = [_hull(mesh.vertices)]
        d = Decomposition(vertices=[p[0] for p in parts], faces=[p[1] for p in parts], key=key, method="coacd")
    if path is not None:
        _save(path, d)
    return d
