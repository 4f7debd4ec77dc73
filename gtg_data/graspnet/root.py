"""GraspNetRoot -> Scene -> Camera -> Frame over a GraspNet-1Billion folder (real or synthesized), all lazy."""

from __future__ import annotations

import logging
import re
from functools import cached_property
from pathlib import Path

import numpy as np

from gtg_data.errors import GraspNetFormatError
from gtg_data.graspnet.constants import CAMERAS, camera_from_intrinsics, check_camera, check_scene_id
from gtg_data.graspnet.frame import Frame, FramePaths
from gtg_data.graspnet.io import LazyNpz, read_id_list, read_meta, read_npy
from gtg_data.graspnet.models import GraspLabel, ObjectModel

log = logging.getLogger(__name__)

_SCENE_RE = re.compile(r"^scene_(\d{4})$")
_FRAME_RE = re.compile(r"^(\d{4})\.png$")


class GraspNetRoot:
    """The dataset root: scenes/, models/, grasp_label/, collision_label/ (§a.1)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        if not (self.path / "scenes").is_dir():
            raise GraspNetFormatError(self.path, "not a GraspNet root: no scenes/ folder")
        self._models: dict[int, ObjectModel] = {}

    def __repr__(self) -> str:
        return f"GraspNetRoot({str(self.path)!r})"

    @property
    def scene_ids(self) -> list[int]:
        """Sorted ids of the complete scene folders on disk (temporary/partial folders are not listed)."""
        out = []
        for p in (self.path / "scenes").iterdir():
            m = _SCENE_RE.match(p.name)
            if m and p.is_dir() and int(m.group(1)) <= 189:
                out.append(int(m.group(1)))
        return sorted(out)

    def scene(self, scene_id: int) -> Scene:
        sid = check_scene_id(scene_id)
        folder = self.path / "scenes" / f"scene_{sid:04d}"
        if not folder.is_dir():
            raise GraspNetFormatError(folder, f"scene {sid} not found on disk")
        return Scene(self, sid, folder)

    def model(self, obj_id: int) -> ObjectModel:
        """models/XXX/ of object `obj_id` (cached per root)."""
        oid = int(obj_id)
        if oid not in self._models:
            self._models[oid] = ObjectModel(oid, self.path / "models" / f"{oid:03d}")
        return self._models[oid]

    @property
    def model_ids(self) -> list[int]:
        d = self.path / "models"
        return sorted(int(p.name) for p in d.iterdir() if p.is_dir() and p.name.isdigit()) if d.is_dir() else []

    def grasp_label(self, obj_id: int) -> GraspLabel:
        return GraspLabel(obj_id, self.path / "grasp_label" / f"{int(obj_id):03d}_labels.npz")


class Scene:
    """scenes/scene_XXXX/: object list, collision labels, cameras."""

    def __init__(self, root: GraspNetRoot, scene_id: int, folder: Path):
        self.root = root
        self.scene_id = scene_id
        self.path = folder
        self._collision = LazyNpz(root.path / "collision_label" / f"scene_{scene_id:04d}" / "collision_labels.npz")

    def __repr__(self) -> str:
        return f"Scene({self.scene_id})"

    @cached_property
    def object_ids(self) -> list[int]:
        """0-based object ids from object_id_list.txt: THE object order (XML, cls_indexes, collision labels)."""
        return read_id_list(self.path / "object_id_list.txt")

    def collision_label(self, position: int) -> np.ndarray:
        """(Np,300,12,4) bool scene-collision mask of the `position`-th object of object_ids (arr_<position>)."""
        n = len(self.object_ids)
        if not 0 <= int(position) < n:
            raise ValueError(f"object position {position} outside 0..{n - 1} of scene {self.scene_id}")
        arr = self._collision[f"arr_{int(position)}"]
        if arr.ndim != 4 or arr.shape[1:] != (300, 12, 4):
            raise GraspNetFormatError(self._collision.path, f"arr_{position} has shape {arr.shape}, expected (Np, 300, 12, 4)")
        return arr.astype(bool, copy=False)

    @property
    def cameras(self) -> list[str]:
        return [c for c in CAMERAS if (self.path / c).is_dir()]

    def camera(self, name: str) -> Camera:
        check_camera(name)
        folder = self.path / name
        if not folder.is_dir():
            raise GraspNetFormatError(folder, f"camera folder {name!r} of scene {self.scene_id} not found")
        return Camera(self, name, folder)


class Camera:
    """scenes/scene_XXXX/<camera>/: frames, camera_poses.npy, cam0_wrt_table.npy, camK.npy."""

    def __init__(self, scene: Scene, name: str, folder: Path):
        self.scene = scene
        self.name = name
        self.path = folder

    def __repr__(self) -> str:
        return f"Camera(scene={self.scene.scene_id}, {self.name!r})"

    @cached_property
    def frame_ids(self) -> list[int]:
        """Sorted annotation ids that have a depth/NNNN.png."""
        d = self.path / "depth"
        if not d.is_dir():
            raise GraspNetFormatError(d, "depth folder not found")
        return sorted(int(m.group(1)) for p in d.iterdir() if (m := _FRAME_RE.match(p.name)))

    @cached_property
    def camera_poses(self) -> np.ndarray:
        """(F,4,4) T_cam0<-camN (256 in the real data; one per written frame in synthesized data)."""
        return read_npy(self.path / "camera_poses.npy", shape=(None, 4, 4), name="camera_poses").astype(np.float64)

    @cached_property
    def cam0_wrt_table(self) -> np.ndarray:
        """(4,4) T_table<-cam0."""
        return read_npy(self.path / "cam0_wrt_table.npy", shape=(4, 4), name="cam0_wrt_table").astype(np.float64)

    @cached_property
    def camK(self) -> np.ndarray:
        return read_npy(self.path / "camK.npy", shape=(3, 3), name="camK").astype(np.float64)

    def camera_pose_table(self, frame_id: int) -> np.ndarray:
        """T_table<-camN = cam0_wrt_table @ camera_poses[N] (§a.5)."""
        poses = self.camera_poses
        if not 0 <= frame_id < len(poses):
            raise GraspNetFormatError(self.path / "camera_poses.npy", f"has {len(poses)} poses, no pose for frame {frame_id}")
        return self.cam0_wrt_table @ poses[frame_id]

    def frame(self, frame_id: int) -> Frame:
        fid = int(frame_id)
        if fid != frame_id or not 0 <= fid <= 9999:
            raise ValueError(f"frame id {frame_id!r} is not a non-negative integer")
        name = f"{fid:04d}"
        depth = self.path / "depth" / f"{name}.png"
        if not depth.is_file():
            raise GraspNetFormatError(depth, f"frame {fid} of scene {self.scene.scene_id} {self.name} not found")
        ws = self.path / "workspace_mask" / f"{name}.png"
        paths = FramePaths(
            rgb=self.path / "rgb" / f"{name}.png",
            depth=depth,
            meta=self.path / "meta" / f"{name}.mat",
            label=self.path / "label" / f"{name}.png",
            annotation=self.path / "annotations" / f"{name}.xml",
            workspace_mask=ws if ws.is_file() else None,
            object_id_list=self.scene.path / "object_id_list.txt",
        )
        return Frame(self.scene.scene_id, self.name, fid, paths=paths, camera_pose_fn=lambda: self.camera_pose_table(fid), root=self.scene.root)


def load_frame_dir(path: str | Path, *, camera: str | None = None) -> Frame:
    """A lone frame in graspnet-baseline's demo layout: color.png, depth.png, meta.mat, optional
    workspace_mask.png and label.png. Intrinsics and depth factor come from meta.mat, object poses from its
    poses; no table pose. `camera` None: the GraspNet camera whose intrinsics meta.mat holds (an error
    naming the intrinsics when they are another camera's: then name it)."""
    path = Path(path)
    if camera is not None:
        check_camera(camera)
    if not path.is_dir():
        raise GraspNetFormatError(path, "frame folder not found")
    for name in ("color.png", "depth.png", "meta.mat"):
        if not (path / name).is_file():
            raise GraspNetFormatError(path / name, "file not found (lone-frame layout needs color.png, depth.png, meta.mat)")
    K = read_meta(path / "meta.mat")["intrinsic_matrix"]
    seen = camera_from_intrinsics(K)
    if camera is None:
        if seen is None:
            raise GraspNetFormatError(path / "meta.mat", f"intrinsics fx, fy, cx, cy = {K[0, 0]:.2f}, {K[1, 1]:.2f}, "
                                      f"{K[0, 2]:.2f}, {K[1, 2]:.2f} are neither GraspNet camera's; name the camera "
                                      "(--camera kinect|realsense) to choose the dump folder")
        camera = seen
    elif seen is not None and seen != camera:
        log.warning("%s: intrinsics are the %s's, but the frame is taken as %s", path / "meta.mat", seen, camera)
    label = path / "label.png"
    ws = path / "workspace_mask.png"
    paths = FramePaths(
        rgb=path / "color.png",
        depth=path / "depth.png",
        meta=path / "meta.mat",
        label=label if label.is_file() else None,
        annotation=None,
        workspace_mask=ws if ws.is_file() else None,
    )
    return Frame(None, camera, 0, paths=paths)
