"""SceneModel: the evaluator's view of one frame in its camera frame (graspnet.md §c.1).

Object ids and poses (T_cam<-obj), each object's model vertices voxel-down-sampled at 0.008 (Open3D
semantics) and posed, the object meshes (object frame; rays are cast in the object frame, which equals
casting on the posed mesh), and the table: a 125 x 125 x 6 point grid over x, y in [-0.5, 0.5],
z in [-0.05, 0] of the table frame, moved into the camera with inv(cam0_wrt_table @ camera_poses[N]).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from gtg_data.geometry import invert_transform, transform_points, voxel_downsample_mean
from gtg_data.open3d_import import load_open3d

log = logging.getLogger(__name__)


@dataclass(frozen=True, kw_only=True)
class TableConfig:
    """The evaluator's table cloud (graspnet.md §c.1)."""

    num_xy: int = 125  # grid values per axis over [-half_size, half_size]
    half_size: float = 0.5  # table spans x, y in [-0.5, 0.5] (table frame)
    num_z: int = 6  # z layers -0.05, -0.04, ..., 0.0
    thickness: float = 0.05  # slab z in [-0.05, 0]


def table_points(config: TableConfig = TableConfig()) -> np.ndarray:
    """(num_xy^2 * num_z, 3) table-frame grid points of the evaluator's table slab."""
    xy = np.linspace(-config.half_size, config.half_size, config.num_xy)
    z = np.linspace(-config.thickness, 0.0, config.num_z)
    X, Y, Z = np.meshgrid(xy, xy, z, indexing="ij")
    return np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1)


class SceneModel:
    """Objects (ids, poses, voxelised points, meshes) and table of one frame, in the camera frame.

    object_ids: K ids; poses: (K,4,4) or {id: (4,4)} T_cam<-obj; model_points: K arrays of object-frame
    points (voxelised here at `voxel_size`; None keeps them as given); meshes: K trimesh.Trimesh in the
    object frame (or None: no force closure possible); table_to_camera: T_cam<-table (None: no table);
    sdfs: K signed distance grids in the object frame for the "sdf" contact model, each an SdfGrid, a path
    of a textured.sdf (read on first use, cached per process) or None (built from the mesh on first use).
    """

    def __init__(
        self,
        object_ids,
        poses,
        model_points,
        *,
        meshes=None,
        table_to_camera: np.ndarray | None = None,
        voxel_size: float | None = 0.008,
        table: TableConfig = TableConfig(),
        sdfs=None,
    ):
        self.object_ids = np.asarray(object_ids, np.int64).reshape(-1)
        K = len(self.object_ids)
        if isinstance(poses, dict):
            missing = [int(i) for i in self.object_ids if int(i) not in poses]
            if missing:
                raise ValueError(f"SceneModel: no pose for object id(s) {missing}")
            poses = [poses[int(i)] for i in self.object_ids]
        self.poses = np.asarray(poses, np.float64).reshape(K, 4, 4)
        if len(model_points) != K:
            raise ValueError(f"SceneModel: {len(model_points)} model point arrays for {K} objects")
        self.meshes = meshes if isinstance(meshes, LazyMeshes) else (list(meshes) if meshes is not None else [None] * K)
        if len(self.meshes) != K:
            raise ValueError(f"SceneModel: {len(self.meshes)} meshes for {K} objects")
        self.voxel_size = voxel_size
        pts = []
        for i, p in enumerate(model_points):
            p = np.asarray(p, np.float64).reshape(-1, 3)
            if len(p) == 0:
                raise ValueError(f"SceneModel: object {self.object_ids[i]} has no model points")
            pts.append(voxel_downsample_mean(p, voxel_size) if voxel_size else p)
        self.model_points = pts  # object frame, voxelised
        self.object_points = [transform_points(T, p) for T, p in zip(self.poses, pts)]  # camera frame
        self.table_to_camera = None if table_to_camera is None else np.asarray(table_to_camera, np.float64)
        self.table_config = table
        if self.table_to_camera is None:
            self.table_points = np.zeros((0, 3))
        else:
            self.table_points = transform_points(self.table_to_camera, table_points(table))
        self.sdfs = list(sdfs) if sdfs is not None else [None] * K
        if len(self.sdfs) != K:
            raise ValueError(f"SceneModel: {len(self.sdfs)} SDFs for {K} objects")
        self._raycasters: dict[int, object] = {}
        self._fields: dict[tuple, object] = {}

    @classmethod
    def from_frame(cls, frame, root, *, voxel_size: float = 0.008, table: TableConfig = TableConfig(),
                   cache: dict | None = None) -> SceneModel:
        """The scene of a reader Frame (gtg_data.graspnet) with models from `root`.

        `cache` (a dict kept by the caller) reuses the voxelised points and meshes across frames of a scene.
        """
        if hasattr(frame, "check_objects"):
            frame.check_objects()  # labels need every object of the frame: its files must agree
        ids = [int(i) for i in np.asarray(frame.object_ids).reshape(-1)]
        cache = {} if cache is None else cache
        pts, models, sdfs = [], [], []
        for i in ids:
            key = (i, voxel_size)
            if key not in cache:
                model = root.model(i)
                p = np.asarray(model.points, np.float64)
                sdf = model.sdf_path if model.sdf_path.is_file() else None
                cache[key] = (voxel_downsample_mean(p, voxel_size) if voxel_size else p, model, sdf)
            pts.append(cache[key][0])
            models.append(cache[key][1])
            sdfs.append(cache[key][2])
        table_to_camera = invert_transform(np.asarray(frame.camera_pose_table, np.float64))
        # meshes are read when first used (mesh contacts, exact collisions, an object without textured.sdf):
        # the default SDF model needs only the points and the SDF files
        return cls(ids, frame.object_poses, pts, meshes=LazyMeshes(models), table_to_camera=table_to_camera,
                   voxel_size=None, table=table, sdfs=sdfs)

    def __len__(self) -> int:
        return len(self.object_ids)

    def index_of(self, object_id: int) -> int:
        hits = np.nonzero(self.object_ids == object_id)[0]
        if len(hits) == 0:
            raise ValueError(f"object id {object_id} is not in this scene ({self.object_ids.tolist()})")
        return int(hits[0])

    def indices_of(self, object_ids, *, missing: int = -1) -> np.ndarray:
        """Scene index of each object id (first match, as :meth:`index_of`), `missing` for ids not in the scene."""
        want = np.asarray(object_ids, np.int64).reshape(-1)
        ids = np.asarray(self.object_ids, np.int64)
        out = np.full(len(want), missing, np.int64)
        if len(ids) == 0 or len(want) == 0:
            return out
        order = np.argsort(ids, kind="stable")  # stable: the first index of a repeated id comes first
        at = np.minimum(np.searchsorted(ids[order], want), len(ids) - 1)
        found = ids[order][at] == want
        out[found] = order[at[found]]
        return out

    def scene_points(self) -> tuple[np.ndarray, np.ndarray]:
        """All voxelised object points plus the table points (camera frame) and their owner index (-1 table)."""
        parts = [*self.object_points, self.table_points]
        owner = np.concatenate(
            [np.full(len(p), i, np.int32) for i, p in enumerate(self.object_points)]
            + [np.full(len(self.table_points), -1, np.int32)]
        )
        return np.concatenate(parts, axis=0), owner

    def object_aabbs(self) -> np.ndarray:
        """(K, 2, 3) camera-frame AABBs (min, max) of the voxelised posed models."""
        return np.stack([np.stack([p.min(axis=0), p.max(axis=0)]) for p in self.object_points])

    def raycaster(self, index: int):
        """Open3D RaycastingScene of object `index` (object frame), built once."""
        if index not in self._raycasters:
            o3d = load_open3d()

            mesh = self.meshes[index]
            if mesh is None:
                self._raycasters[index] = None
            else:
                rc = o3d.t.geometry.RaycastingScene()
                rc.add_triangles(
                    o3d.core.Tensor(np.asarray(mesh.vertices, np.float32)),
                    o3d.core.Tensor(np.asarray(mesh.faces, np.uint32)),
                )
                self._raycasters[index] = rc
        return self._raycasters[index]

    def sdf_grid(self, index: int):
        """SdfGrid of object `index`: as given, read from its textured.sdf, or built from its mesh (warned once)."""
        from gtg_data.graspnet.sdf import SdfGrid, load_sdf, mesh_sdf

        s = self.sdfs[index]
        if isinstance(s, SdfGrid):
            return s
        if s is not None:
            return load_sdf(s)
        mesh = self.meshes[index]
        if mesh is None:
            return None
        oid = int(self.object_ids[index])
        if oid not in _WARNED:
            log.info("object %s has no textured.sdf; building its SDF from the mesh (gtg-data make-sdf writes one)", oid)
            _WARNED.add(oid)
        return mesh_sdf(mesh)

    def sdf_field(self, index: int, config):
        """The contact model's view (labels.sdf_contacts.SdfField) of object `index`'s SDF, built once per config."""
        key = (index, config)
        if key not in self._fields:
            from gtg_data.labels.sdf_contacts import SdfField

            grid = self.sdf_grid(index)
            self._fields[key] = None if grid is None else SdfField(grid, config)
        return self._fields[key]

    def sdf_hashes(self) -> dict[int, str | None]:
        """Content hash of each object's SDF (None for objects without mesh or SDF)."""
        out = {}
        for i, oid in enumerate(self.object_ids):
            g = self.sdf_grid(i)
            out[int(oid)] = None if g is None else g.content_hash
        return out

    def __getstate__(self):  # RaycastingScene is not picklable; rebuild lazily in the worker
        state = self.__dict__.copy()
        state["_raycasters"] = {}
        state["_fields"] = {}
        return state

    def __setstate__(self, state):
        state.setdefault("sdfs", [None] * len(state["object_ids"]))
        state.setdefault("_fields", {})
        self.__dict__.update(state)


_WARNED: set = set()


class LazyMeshes(Sequence):
    """The objects' meshes (ObjectModel.mesh), each read on first access and kept by its model."""

    def __init__(self, models):
        self._models = list(models)

    def __len__(self) -> int:
        return len(self._models)

    def __getitem__(self, index):
        if isinstance(index, slice):
            return [m.mesh for m in self._models[index]]
        return self._models[index].mesh
