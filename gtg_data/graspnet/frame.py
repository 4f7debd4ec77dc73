"""One RGB-D frame of a GraspNet layout: images, meta, poses, workspace mask and point clouds (lazy)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from gtg_data.errors import GraspNetFormatError
from gtg_data.geometry import backproject, transform_points
from gtg_data.graspnet.io import read_annotation_xml, read_meta, read_png

WORKSPACE_OUTLIER = 0.02  # graspnet-baseline get_workspace_mask(outlier=0.02): box growth in metres (§d.3)


@dataclass(frozen=True, kw_only=True)
class FramePaths:
    """The files of one frame; label/annotation/workspace_mask are None where the layout has none."""

    rgb: Path
    depth: Path
    meta: Path
    label: Path | None = None
    annotation: Path | None = None
    workspace_mask: Path | None = None
    object_id_list: Path | None = None  # the scene's object_id_list.txt (None for a lone-frame folder)


@dataclass(frozen=True, kw_only=True)
class PointCloud:
    """Camera-frame points with their colour, pixel (row, col) and object id (-1 table/background/unknown)."""

    points: np.ndarray  # (N,3) float32, metres, camera frame
    colors: np.ndarray  # (N,3) float32 in [0,1]
    pixels: np.ndarray  # (N,2) int64 (row, col)
    labels: np.ndarray  # (N,) int64 object id (0-based) or -1

    def __len__(self) -> int:
        return len(self.points)


def baseline_workspace_mask(
    depth_m, label, K, *, T_table_cam, outlier: float = WORKSPACE_OUTLIER, fill_holes: bool = True
) -> np.ndarray:
    """graspnet-baseline's workspace rule (§d.3): the axis-aligned box, in the TABLE frame, around the
    object (label > 0) points, grown by `outlier` on every side (strict inequalities), applied to all pixels.

    Deviation: object pixels without depth are left out of the box (the baseline back-projects them to the
    camera centre, which stretches the box up to the camera).
    Extension: pixels WITHOUT depth inside the image-space convex hull of the selected pixels are also in the
    mask (`fill_holes`), so that "missing depth inside the workspace" exists and can be inpainted (GtG 2.0's
    Navier-Stokes step); they add no points to a cloud, having no depth. No object pixel with depth gives an
    all-False mask.
    """
    pts, (rows, cols) = backproject(depth_m, K)
    mask = np.zeros(np.shape(depth_m), bool)
    if len(pts) == 0:
        return mask
    if T_table_cam is not None:
        pts = transform_points(T_table_cam, pts)
    fg = np.asarray(label)[rows, cols] > 0
    if not fg.any():
        return mask
    lo = pts[fg].min(axis=0) - outlier
    hi = pts[fg].max(axis=0) + outlier
    inside = np.all((pts > lo) & (pts < hi), axis=1)
    mask[rows[inside], cols[inside]] = True
    if fill_holes and inside.sum() >= 3:
        import cv2

        hull = cv2.convexHull(np.stack([cols[inside], rows[inside]], axis=1).astype(np.int32))
        footprint = np.zeros(mask.shape, np.uint8)
        cv2.fillConvexPoly(footprint, hull, 1)
        depth = np.asarray(depth_m)
        missing = ~(np.isfinite(depth) & (depth > 0))
        mask |= (footprint > 0) & missing
    return mask


class Frame:
    """A frame (scene, camera, annotation id). Every array is read on first access and cached."""

    def __init__(
        self,
        scene_id: int | None,
        camera: str,
        frame_id: int,
        *,
        paths: FramePaths,
        camera_pose_fn: Callable[[], np.ndarray] | None = None,
        root=None,
    ):
        self.scene_id = scene_id
        self.camera = camera
        self.frame_id = frame_id
        self.paths = paths
        self.root = root  # the GraspNetRoot the frame came from (None for a lone-frame folder)
        self._camera_pose_fn = camera_pose_fn

    def __repr__(self) -> str:
        return f"Frame(scene={self.scene_id}, camera={self.camera!r}, frame={self.frame_id})"

    @property
    def description(self) -> str:
        """What the frame is, for titles: "scene 3, kinect, frame 12" or "frame folder NAME (kinect)"."""
        if self.scene_id is None:
            return f"frame folder {self.paths.depth.parent.name} ({self.camera})"
        return f"scene {self.scene_id}, {self.camera}, frame {self.frame_id}"

    # --- images -------------------------------------------------------------------------------------
    @cached_property
    def depth_raw(self) -> np.ndarray:
        """(H,W) uint16 depth in the file's units (mm); 0 = missing."""
        return read_png(self.paths.depth, "depth")

    @cached_property
    def depth(self) -> np.ndarray:
        """(H,W) float32 depth in metres: depth_raw / factor_depth."""
        return (self.depth_raw.astype(np.float64) / self.factor_depth).astype(np.float32)

    @cached_property
    def rgb(self) -> np.ndarray:
        """(H,W,3) uint8 colour, RGB order."""
        return read_png(self.paths.rgb, "rgb")

    @property
    def has_label(self) -> bool:
        return self.paths.label is not None

    @cached_property
    def label(self) -> np.ndarray:
        """(H,W) int32 segmentation: 0 background, object id + 1 elsewhere (§a.2)."""
        if self.paths.label is None:
            raise GraspNetFormatError(self.paths.rgb.parent, "this frame layout has no label image")
        return read_png(self.paths.label, "label")

    @property
    def segmentation(self) -> np.ndarray:
        """Alias of `label`."""
        return self.label

    # --- meta ---------------------------------------------------------------------------------------
    @cached_property
    def meta(self) -> dict:
        """The checked meta .mat contents (intrinsic_matrix, factor_depth, cls_indexes, poses)."""
        return read_meta(self.paths.meta)

    @property
    def intrinsics(self) -> np.ndarray:
        """(3,3) float64 K from the meta file (the baseline's source)."""
        return self.meta["intrinsic_matrix"]

    @property
    def factor_depth(self) -> float:
        return self.meta["factor_depth"]

    @cached_property
    def object_ids(self) -> np.ndarray:
        """0-based object ids in the frame (meta cls_indexes - 1), in object_id_list order."""
        return self.meta["cls_indexes"] - 1

    @cached_property
    def meta_poses(self) -> dict[int, np.ndarray]:
        """{object id: T_cam<-obj (4,4) float64} from the meta poses (3,4,K)."""
        p = self.meta["poses"].astype(np.float64)
        out = {}
        for i, oid in enumerate(self.object_ids.tolist()):
            T = np.eye(4)
            T[:3] = p[:, :, i]
            out[int(oid)] = T
        return out

    def check_objects(self) -> None:
        """The objects of meta `cls_indexes`, the annotation XML and the scene's object_id_list.txt agree
        (as sets); GraspNetFormatError naming both files of the first disagreement. A frame whose meta leaves
        out an object would otherwise label grasps without that object's geometry."""
        from gtg_data.graspnet.io import read_id_list

        sources = [(self.paths.meta, "meta cls_indexes", {int(i) for i in self.object_ids.tolist()})]
        if self.paths.annotation is not None:
            sources.append((self.paths.annotation, "annotation XML", set(self.object_poses)))
        if self.paths.object_id_list is not None:
            sources.append((self.paths.object_id_list, "object_id_list.txt", set(read_id_list(self.paths.object_id_list))))
        path0, name0, ids0 = sources[0]
        for path, name, ids in sources[1:]:
            if ids != ids0:
                only0, only1 = sorted(ids0 - ids), sorted(ids - ids0)
                raise GraspNetFormatError(path0, f"frame {self.frame_id} of scene {self.scene_id} {self.camera}: "
                                                 f"{name0} and {name} ({path}) list different objects: only in "
                                                 f"{name0} {only0}, only in {name} {only1}")

    @cached_property
    def object_poses(self) -> dict[int, np.ndarray]:
        """{object id: T_cam<-obj (4,4)} from the annotation XML (meta poses in a lone-frame folder)."""
        if self.paths.annotation is None:
            return self.meta_poses
        return read_annotation_xml(self.paths.annotation)[1]

    @cached_property
    def camera_pose_table(self) -> np.ndarray:
        """(4,4) T_table<-cam = cam0_wrt_table @ camera_poses[frame] (§a.5)."""
        if self._camera_pose_fn is None:
            raise GraspNetFormatError(self.paths.meta.parent, "no camera_poses.npy / cam0_wrt_table.npy for this frame")
        return self._camera_pose_fn()

    @cached_property
    def object_poses_table(self) -> dict[int, np.ndarray]:
        """{object id: T_table<-obj} = camera_pose_table @ T_cam<-obj; the same in every frame of a scene."""
        Tc = self.camera_pose_table
        return {k: Tc @ v for k, v in self.object_poses.items()}

    # --- masks and clouds ---------------------------------------------------------------------------
    @cached_property
    def workspace_mask(self) -> np.ndarray:
        """(H,W) bool: the workspace_mask PNG where the layout has one, else baseline_workspace_mask
        (table-frame box of the object points grown by 0.02; camera frame when no table pose is known)."""
        if self.paths.workspace_mask is not None and self.paths.workspace_mask.is_file():
            return read_png(self.paths.workspace_mask, "mask")
        T = self.camera_pose_table if self._camera_pose_fn is not None else None
        return baseline_workspace_mask(self.depth, self.label, self.intrinsics, T_table_cam=T)

    def point_cloud(self, *, mask: str | None = "workspace") -> PointCloud:
        """Back-projected valid-depth pixels (§a.2), restricted to mask "workspace", "objects" (label > 0)
        or None (all)."""
        if mask == "workspace":
            m = self.workspace_mask
        elif mask == "objects":
            m = self.label > 0
        elif mask is None:
            m = None
        else:
            raise ValueError(f"point_cloud mask must be 'workspace', 'objects' or None, got {mask!r}")
        pts, (rows, cols) = backproject(self.depth, self.intrinsics, m)
        colors = self.rgb[rows, cols].astype(np.float32) / 255.0
        if self.has_label:
            labels = self.label[rows, cols].astype(np.int64) - 1
        else:
            labels = np.full(len(rows), -1, np.int64)
        pixels = np.stack([rows, cols], axis=1).astype(np.int64)
        return PointCloud(points=pts, colors=colors, pixels=pixels, labels=labels)
