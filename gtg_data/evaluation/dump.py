"""Prediction dumps in the graspnet-baseline layout: DUMP/scene_XXXX/<camera>/NNNN.npy, one (N, 17) array each.

Every file is checked: readable without pickle, 2-D with 17 columns, floating dtype, at most `max_grasps`
rows (checked from the .npy header, before anything is loaded), finite values, widths >= 0, orthonormal
rotations with det +1, and object ids that are -1 / 0 ("unknown") or objects of the scene.
on_invalid="error" raises DumpFormatError naming the file and the first bad row; "skip" drops the bad
rows and returns a warning per problem. The file is memory-mapped and checked in blocks of rows, so
checking needs no float64 copy of the whole file.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gtg_data.errors import DumpFormatError
from gtg_data.grasp import COL_OBJECT, COL_ROT, COL_WIDTH, GraspArray

MAX_GRASPS = 1_000_000  # default limit of rows per dump file (68 MB float32; EvalConfig.max_grasps)
_BLOCK = 65_536  # rows checked at a time


def dump_path(dump: str | Path, *, scene_id: int, camera: str, frame_id: int) -> Path:
    """DUMP/scene_XXXX/<camera>/NNNN.npy: the prediction file of one frame (graspnet-baseline layout)."""
    return Path(dump) / f"scene_{int(scene_id):04d}" / camera / f"{int(frame_id):04d}.npy"


def _row_problems(a: np.ndarray, object_ids, atol: float) -> list[tuple[np.ndarray, str]]:
    """(bad-row mask, problem) pairs for a float (N, 17) array."""
    out = []
    finite = np.isfinite(a).all(axis=1)
    out.append((~finite, "NaN or inf value"))
    width = np.where(finite, a[:, COL_WIDTH], 0.0)
    out.append((width < 0, "width (column 1) is negative"))
    R = np.where(finite[:, None, None], a[:, COL_ROT].reshape(-1, 3, 3), np.eye(3))
    ortho = np.abs(R @ R.transpose(0, 2, 1) - np.eye(3)).max(axis=(1, 2)) < atol
    det = np.linalg.det(R)
    out.append((finite & ~ortho, "rotation (columns 4..12) is not orthonormal"))
    out.append((finite & ortho & (np.abs(det - 1) >= atol), "rotation has determinant -1 (a reflection)"))
    ids = np.where(finite, a[:, COL_OBJECT], -1.0)
    integral = np.abs(ids - np.rint(ids)) < 1e-6
    out.append((~integral, "object id (column 16) is not an integer"))
    if object_ids is not None:
        allowed = np.asarray(sorted({-1, 0, *[int(i) for i in object_ids]}), np.float64)
        known = np.isin(np.rint(ids), allowed)
        out.append((integral & ~known, f"object id (column 16) is not -1/0 or an object of the scene {sorted(int(i) for i in object_ids)}"))
    return out


def read_dump_file(path: str | Path, object_ids=None, *, on_invalid: str = "error",
                   atol: float = 1e-3, max_grasps: int = MAX_GRASPS) -> tuple[GraspArray, list[str]]:
    """Load and validate one dump file; returns the (kept) grasps and the warnings of skipped rows.
    A file of more than `max_grasps` rows is refused (DumpFormatError) without being read."""
    path = Path(path)
    if on_invalid not in ("error", "skip"):
        raise ValueError(f"on_invalid must be 'error' or 'skip', got {on_invalid!r}")
    if not path.is_file():
        raise DumpFormatError(path, "missing prediction file")
    try:
        a = np.load(path, allow_pickle=False, mmap_mode="r")
    except ValueError as exc:
        raise DumpFormatError(path, f"not a plain .npy array (object arrays / pickles are refused): {exc}") from exc
    except OSError as exc:
        raise DumpFormatError(path, f"unreadable .npy file: {exc}") from exc
    if not isinstance(a, np.ndarray):
        raise DumpFormatError(path, f"expected one array, got {type(a).__name__}")
    if a.ndim == 1 and a.size == 0:
        a = np.zeros((0, 17), np.float32)
    if a.ndim != 2 or a.shape[1] != 17:
        raise DumpFormatError(path, f"expected shape (N, 17), got {a.shape}")
    if a.dtype.kind != "f":
        raise DumpFormatError(path, f"expected a floating dtype, got {a.dtype}")
    if len(a) > max_grasps:
        raise DumpFormatError(path, f"{len(a):,} grasps exceed the limit of {max_grasps:,} per frame "
                                    "(evaluate --max-grasps N raises it; the protocol evaluates at most 10 per "
                                    "object after NMS)")
    bad = np.zeros(len(a), bool)
    found: dict[tuple[int, str], tuple[int, int]] = {}  # (check, problem) -> (rows, first row)
    for start in range(0, len(a), _BLOCK):
        block = np.asarray(a[start:start + _BLOCK], np.float64)
        for check, (mask, problem) in enumerate(_row_problems(block, object_ids, atol)):
            rows = np.nonzero(mask & ~bad[start:start + len(block)])[0]
            if len(rows) == 0:
                continue
            if on_invalid == "error":
                raise DumpFormatError(path, problem, start + int(rows[0]))
            n, first = found.get((check, problem), (0, start + int(rows[0])))
            found[(check, problem)] = (n + len(rows), first)
            bad[start:start + len(block)] |= mask
    warnings = [f"{path}: skipped {n} row(s) (first row {first}): {problem}"
                for (_, problem), (n, first) in sorted(found.items())]
    return GraspArray(np.array(a[~bad] if bad.any() else a, np.float32)), warnings  # a copy: not the mapped file
