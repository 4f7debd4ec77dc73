"""Object models (models/XXX/) and dense grasp labels (grasp_label/XXX_labels.npz), loaded lazily."""

from __future__ import annotations

from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from gtg_data.errors import GraspNetFormatError
from gtg_data.graspnet.io import LazyNpz

if TYPE_CHECKING:
    import trimesh


def load_mesh(path: Path, *, process: bool = True) -> trimesh.Trimesh:
    """A triangle mesh file as one trimesh; GraspNetFormatError naming the file when missing or unreadable."""
    import trimesh  # here, not at the top: reading frames (predict) must not pay its ~1.4 s import

    path = Path(path)
    if not path.is_file():
        raise GraspNetFormatError(path, "file not found")
    try:
        mesh = trimesh.load(str(path), force="mesh", process=process, skip_materials=True)
    except Exception as exc:
        raise GraspNetFormatError(path, f"unreadable mesh: {exc}") from exc
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.vertices) == 0:
        raise GraspNetFormatError(path, "file holds no vertices")
    return mesh


class ObjectModel:
    """models/XXX/: `.points` = nontextured.ply vertices (the evaluator's point model), `.mesh` = textured.obj
    (falling back to nontextured.ply) as a trimesh with duplicate vertices merged, `.sdf` = textured.sdf
    (the evaluator's contact geometry). dex_models/*.pkl (pickles) are never read."""

    def __init__(self, obj_id: int, folder: str | Path):
        self.obj_id = int(obj_id)
        self.folder = Path(folder)
        if not self.folder.is_dir():
            raise GraspNetFormatError(self.folder, f"model folder of object {obj_id} not found")

    @property
    def ply_path(self) -> Path:
        return self.folder / "nontextured.ply"

    @property
    def obj_path(self) -> Path:
        return self.folder / "textured.obj"

    @property
    def sdf_path(self) -> Path:
        return self.folder / "textured.sdf"

    @property
    def sdf(self):
        """textured.sdf as an SdfGrid (SDFGen text, §c.6), read on first use and cached per process."""
        from gtg_data.graspnet.sdf import load_sdf

        return load_sdf(self.sdf_path)

    @cached_property
    def points(self) -> np.ndarray:
        """(V,3) float32 vertices of nontextured.ply, object frame, metres (unprocessed, file order)."""
        return np.asarray(load_mesh(self.ply_path, process=False).vertices, np.float32)

    @cached_property
    def mesh(self) -> trimesh.Trimesh:
        """Triangle mesh of the object (textured.obj, else nontextured.ply); watertight for synthesized models."""
        path = self.obj_path if self.obj_path.is_file() else self.ply_path
        return load_mesh(path, process=True)


class GraspLabel:
    """grasp_label/XXX_labels.npz (§a.6). `points` is cached; `offsets`, `scores` and `collision` are big
    (Np x 14,400 each) and read from the file on every access (keep the array you get)."""

    def __init__(self, obj_id: int, path: str | Path):
        self.obj_id = int(obj_id)
        self.path = Path(path)
        if not self.path.is_file():
            raise GraspNetFormatError(self.path, f"grasp label file of object {obj_id} not found")
        self._npz = LazyNpz(self.path)

    @cached_property
    def points(self) -> np.ndarray:
        """(Np,3) float32 grasp points, object frame."""
        pts = np.asarray(self._npz["points"], np.float32)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise GraspNetFormatError(self.path, f"points has shape {pts.shape}, expected (Np, 3)")
        return pts

    def _grid(self, key: str, tail: tuple) -> np.ndarray:
        arr = self._npz[key]
        want = (len(self.points), *tail)
        if arr.shape != want:
            raise GraspNetFormatError(self.path, f"{key} has shape {arr.shape}, expected {want}")
        return arr

    @property
    def offsets(self) -> np.ndarray:
        """(Np,300,12,4,3) [angle, depth, width]."""
        return self._grid("offsets", (300, 12, 4, 3))

    @property
    def scores(self) -> np.ndarray:
        """(Np,300,12,4) minimal friction coefficient mu (lower is better, -1 none)."""
        return self._grid("scores", (300, 12, 4))

    @property
    def collision(self) -> np.ndarray:
        """(Np,300,12,4) bool object self-collision flag (unused by graspnetAPI and the baseline)."""
        return self._grid("collision", (300, 12, 4))
