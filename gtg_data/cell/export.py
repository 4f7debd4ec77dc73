"""Write the captures of a session as frames in the GraspNet-1Billion layout, so the dataset tools
(gtg_data.graspnet) can read them: scenes/scene_XXXX/kinect/{depth,rgb,label,meta}/NNNN.*, camK.npy,
camera_poses.npy, cam0_wrt_table.npy."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import scipy.io

from gtg_data.geometry import invert_transform
from gtg_data.sessions.reader import SessionLog, SessionLogError, candidates_of_captures, read_session

GRASPNET_SIZE = (1280, 720)  # (width, height) the GraspNet reader requires (graspnet.md §a.2)


def fit_to_canvas(shape_hw, size=GRASPNET_SIZE):
    """Scale s and (left, top) padding that put an (H,W) image centred into a size=(W,H) canvas."""
    H, W = shape_hw
    s = min(size[0] / W, size[1] / H)
    w, h = int(round(W * s)), int(round(H * s))
    return s, (w, h), ((size[0] - w) // 2, (size[1] - h) // 2)


def _resample(img: np.ndarray, s, wh, pad, size=GRASPNET_SIZE) -> np.ndarray:
    """Nearest-neighbour rescale (no depth mixing across edges) and zero padding into the canvas."""
    r = cv2.resize(img, wh, interpolation=cv2.INTER_NEAREST)
    out = np.zeros((size[1], size[0], *img.shape[2:]), img.dtype)
    out[pad[1]: pad[1] + wh[1], pad[0]: pad[0] + wh[0]] = r
    return out


def _scaled_K(K: np.ndarray, s, pad) -> np.ndarray:
    K2 = K.astype(np.float64).copy()
    K2[0, 0] *= s
    K2[1, 1] *= s
    K2[0, 2] = (K[0, 2] + 0.5) * s - 0.5 + pad[0]
    K2[1, 2] = (K[1, 2] + 0.5) * s - 0.5 + pad[1]
    return K2


@dataclass(frozen=True, kw_only=True)
class SceneExport:
    """What export_scene wrote: the scene folders, frames per folder, and the SessionLog read (its
    `complete` False: only the intact captures were written, its `notes` and `lost` say what was lost)."""

    folders: list[Path]
    frames: list[int]
    log: SessionLog

    @property
    def complete(self) -> bool:
        return self.log.complete

    @property
    def summary(self) -> str:
        return f"{sum(self.frames)} frame(s) in {len(self.folders)} scene(s)"


def _scene_of_captures(caps, candidates) -> list[int]:
    """The session scene of each capture: that of its candidates message (sessions.candidates_of_captures,
    by log time); a capture after the last candidates message takes the last scene."""
    if not candidates:
        return [1] * len(caps)
    return [candidates[j].scene for j in candidates_of_captures(caps, candidates)]  # -1: the last one


def export_scene(session: str | Path, out_root: str | Path, *, fit: str = "graspnet",
                 camera: str = "kinect") -> SceneExport:
    """Export every capture; returns the written scene folders and whether the session was complete.
    fit: 'graspnet' (resample into 1280x720, the reader's required size, intrinsics adjusted) or 'native'
    (as captured, e.g. 640x480). A truncated or damaged session exports its intact captures
    (SceneExport.complete False, the losses in .notes)."""
    if fit not in ("graspnet", "native"):
        raise ValueError(f"fit must be 'graspnet' or 'native', got {fit!r}")
    log = read_session(session)
    caps = log.captures()
    if not caps:
        raise SessionLogError(session, "the session contains no captures to export"
                              + (f"; {log.notes[-1]}" if log.notes else ""))
    cal = log.metadata.get("gtg.calibration") or {}
    table_z = float(cal.get("table_z", 0.0))
    T_table_base = np.eye(4)
    T_table_base[2, 3] = -table_z
    groups: dict[int, list] = {}
    cands = sorted(log.candidates(), key=lambda c: c.log_time)
    for c, scene_no in zip(caps, _scene_of_captures(caps, cands)):
        groups.setdefault(scene_no, []).append(c)
    out_root = Path(out_root)
    written, frames = [], []
    for scene_no, group in sorted(groups.items()):
        folder = out_root / "scenes" / f"scene_{scene_no - 1:04d}" / camera
        for sub in ("depth", "rgb", "label", "meta"):
            (folder / sub).mkdir(parents=True, exist_ok=True)
        poses, K_out = [], None
        T0 = group[0].camera_to_base if group[0].camera_to_base is not None else np.eye(4)
        for j, c in enumerate(group):
            depth_mm = np.clip(np.rint(c.depth.astype(np.float64) * 1000.0), 0, 65535).astype(np.uint16)
            rgb = c.rgb if c.rgb is not None else np.zeros((*c.depth.shape, 3), np.uint8)
            label = c.label.astype(np.uint16) if c.label is not None else None
            K = c.intrinsics
            if fit == "graspnet":
                s, wh, pad = fit_to_canvas(c.depth.shape)
                depth_mm, rgb = _resample(depth_mm, s, wh, pad), _resample(rgb, s, wh, pad)
                label = None if label is None else _resample(label, s, wh, pad)
                K = _scaled_K(K, s, pad)
            name = f"{j:04d}"
            cv2.imwrite(str(folder / "depth" / f"{name}.png"), depth_mm)
            cv2.imwrite(str(folder / "rgb" / f"{name}.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
            if label is not None:
                cv2.imwrite(str(folder / "label" / f"{name}.png"), label)
            # object poses are not observed by the cell: no cls_indexes / poses (and no annotations/)
            scipy.io.savemat(str(folder / "meta" / f"{name}.mat"), {
                "intrinsic_matrix": K, "factor_depth": np.array([[1000.0]]),
                "cls_indexes": np.zeros((1, 0)), "poses": np.zeros((3, 4, 0), np.float32)})
            T = c.camera_to_base if c.camera_to_base is not None else np.eye(4)
            poses.append(invert_transform(T0) @ T)  # camera_poses.npy: T_cam0<-cam_j
            K_out = K
        if not any((folder / "label").iterdir()):
            (folder / "label").rmdir()
        np.save(folder / "camK.npy", K_out)
        np.save(folder / "camera_poses.npy", np.asarray(poses))
        np.save(folder / "cam0_wrt_table.npy", T_table_base @ T0)  # T_table<-cam0 (table top at z = 0)
        written.append(folder.parent)
        frames.append(len(group))
    return SceneExport(folders=written, frames=frames, log=log)
