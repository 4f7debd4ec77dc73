"""Low-level readers of the GraspNet file formats, each checking what it reads (graspnet.md §a.2-§a.7).

Every problem raises GraspNetFormatError(path, problem) naming the file.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import cv2
import numpy as np
import scipy.io

from gtg_data.errors import GraspNetFormatError
from gtg_data.geometry import make_transform, quat_wxyz_to_matrix
from gtg_data.graspnet.constants import IMAGE_SIZE

META_KEYS = ("intrinsic_matrix", "factor_depth", "cls_indexes", "poses")


def _require(path: Path) -> Path:
    path = Path(path)
    if not path.is_file():
        raise GraspNetFormatError(path, "file not found")
    return path


def read_png(path: str | Path, kind: str) -> np.ndarray:
    """Read a GraspNet PNG unchanged and check size and dtype.

    kind: "rgb" -> (720,1280,3) uint8 in RGB order; "depth" -> (720,1280) uint16 mm;
    "label" -> (720,1280) int32 (file uint8 or uint16); "mask" -> (720,1280) bool (any nonzero).
    """
    path = _require(path)
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise GraspNetFormatError(path, "unreadable image (not a valid PNG)")
    w, h = IMAGE_SIZE
    want = (h, w, 3) if kind == "rgb" else (h, w)
    if img.shape != want:
        raise GraspNetFormatError(path, f"{kind} image has shape {img.shape}, expected {want} ({w}x{h})")
    if kind == "rgb":
        if img.dtype != np.uint8:
            raise GraspNetFormatError(path, f"rgb image has dtype {img.dtype}, expected uint8")
        return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    if kind == "depth":
        if img.dtype != np.uint16:
            raise GraspNetFormatError(path, f"depth image has dtype {img.dtype}, expected uint16 (millimetres)")
        return img
    if kind == "label":
        if img.dtype not in (np.uint8, np.uint16):
            raise GraspNetFormatError(path, f"label image has dtype {img.dtype}, expected uint8 or uint16")
        return img.astype(np.int32)
    if kind == "mask":
        if img.dtype not in (np.uint8, np.uint16, np.bool_):
            raise GraspNetFormatError(path, f"mask image has dtype {img.dtype}, expected 1-bit/uint8")
        return img > 0
    raise ValueError(f"unknown PNG kind {kind!r}")


def read_meta(path: str | Path) -> dict:
    """Read meta/NNNN.mat: intrinsic_matrix (3,3) float64, factor_depth float, cls_indexes (K,) int64 (1-based),
    poses (3,4,K) float32 (§a.3). MATLAB drops a trailing singleton axis, so (3,4) is read as K = 1."""
    path = _require(path)
    try:
        mat = scipy.io.loadmat(str(path))
    except Exception as exc:  # scipy raises ValueError/TypeError/OSError/MatReadError on junk
        raise GraspNetFormatError(path, f"unreadable MATLAB file: {exc}") from exc
    missing = [k for k in META_KEYS if k not in mat]
    if missing:
        raise GraspNetFormatError(path, f"meta file lacks key(s) {missing}; has {sorted(k for k in mat if not k.startswith('__'))}")
    K = np.asarray(mat["intrinsic_matrix"], np.float64)
    if K.shape != (3, 3):
        raise GraspNetFormatError(path, f"intrinsic_matrix has shape {K.shape}, expected (3, 3)")
    factor = np.asarray(mat["factor_depth"], np.float64).reshape(-1)
    if factor.size != 1 or not factor[0] > 0:
        raise GraspNetFormatError(path, f"factor_depth must be one positive number, got {factor}")
    cls = np.asarray(mat["cls_indexes"]).reshape(-1)
    if cls.size and (not np.issubdtype(cls.dtype, np.number) or np.any(cls < 1) or np.any(cls != np.round(cls))):
        raise GraspNetFormatError(path, f"cls_indexes must be 1-based integers, got {cls}")
    poses = np.asarray(mat["poses"], np.float32)
    if poses.ndim == 2:
        poses = poses[:, :, None]
    if poses.shape != (3, 4, cls.size):
        raise GraspNetFormatError(path, f"poses has shape {poses.shape}, expected (3, 4, {cls.size}) for {cls.size} cls_indexes")
    return {"intrinsic_matrix": K, "factor_depth": float(factor[0]), "cls_indexes": cls.astype(np.int64), "poses": poses}


def read_annotation_xml(path: str | Path) -> tuple[list[int], dict[int, np.ndarray]]:
    """Read annotations/NNNN.xml: (object ids in file order, {id: T_cam<-obj (4,4)}) (§a.4).

    The children of each <obj> are taken BY POSITION: 0 id, 3 "x y z", 4 quaternion "w x y z".
    """
    path = _require(path)
    try:
        root = ET.parse(str(path)).getroot()
    except ET.ParseError as exc:
        raise GraspNetFormatError(path, f"malformed XML: {exc}") from exc
    ids: list[int] = []
    poses: dict[int, np.ndarray] = {}
    for i, obj in enumerate(root):
        kids = list(obj)
        if len(kids) < 5:
            raise GraspNetFormatError(path, f"object #{i} has {len(kids)} children, expected 5 (id, name, path, pos, ori)")
        try:
            oid = int((kids[0].text or "").strip())
            t = np.array((kids[3].text or "").split(), np.float64)
            q = np.array((kids[4].text or "").split(), np.float64)
        except ValueError as exc:
            raise GraspNetFormatError(path, f"object #{i}: non-numeric id/pose text ({exc})") from exc
        if t.shape != (3,) or q.shape != (4,) or not np.all(np.isfinite(np.r_[t, q])) or np.linalg.norm(q) == 0:
            raise GraspNetFormatError(path, f"object #{i}: need 3 position and 4 non-zero quaternion values, got {t} {q}")
        ids.append(oid)
        poses[oid] = make_transform(quat_wxyz_to_matrix(q), t)
    return ids, poses


def read_npy(path: str | Path, *, shape: tuple | None = None, name: str = "array") -> np.ndarray:
    """np.load(allow_pickle=False) with a shape check; a None in `shape` matches any length."""
    path = _require(path)
    try:
        arr = np.load(str(path), allow_pickle=False)
    except Exception as exc:
        raise GraspNetFormatError(path, f"unreadable .npy file: {exc}") from exc
    if shape is not None and (arr.ndim != len(shape) or any(s is not None and s != a for s, a in zip(shape, arr.shape))):
        raise GraspNetFormatError(path, f"{name} has shape {arr.shape}, expected {tuple('N' if s is None else s for s in shape)}")
    return arr


def read_id_list(path: str | Path) -> list[int]:
    """object_id_list.txt: one 0-based object id per line (§a.1)."""
    path = _require(path)
    out = []
    for n, line in enumerate(path.read_text().splitlines(), 1):
        if line.strip():
            try:
                out.append(int(line.strip()))
            except ValueError:
                raise GraspNetFormatError(path, f"line {n} is not an integer object id: {line!r}") from None
    return out


class LazyNpz:
    """An npz opened on first use, one array read per access (never the whole file); allow_pickle=False."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self._npz = None

    def _open(self):
        if self._npz is None:
            _require(self.path)
            try:
                self._npz = np.load(str(self.path), allow_pickle=False)
            except Exception as exc:
                raise GraspNetFormatError(self.path, f"unreadable .npz file: {exc}") from exc
        return self._npz

    def keys(self) -> list[str]:
        return list(self._open().files)

    def __getitem__(self, key: str) -> np.ndarray:
        npz = self._open()
        if key not in npz.files:
            raise GraspNetFormatError(self.path, f"no array {key!r}; has {sorted(npz.files)}")
        try:
            return npz[key]
        except Exception as exc:
            raise GraspNetFormatError(self.path, f"array {key!r} unreadable: {exc}") from exc

    def close(self) -> None:
        if self._npz is not None:
            self._npz.close()
            self._npz = None
