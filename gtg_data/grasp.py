"""GraspArray: GraspNet's (N, 17) grasp layout with named views.

Columns (graspnet.md §b.1): 0 score, 1 width, 2 height, 3 depth, 4..12 rotation (row-major, gripper
frame -> scene frame), 13..15 translation, 16 object id. Gripper frame: x = approach, y = closing,
z = height. A gripper-frame point q maps to the scene as p = R q + t.
Provenance and labels never go into these 17 columns; they travel beside the array.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

GRASP_COLUMNS = 17
COL_SCORE, COL_WIDTH, COL_HEIGHT, COL_DEPTH = 0, 1, 2, 3
COL_ROT = slice(4, 13)
COL_TRANS = slice(13, 16)
COL_OBJECT = 16
COLUMN_NAMES = (
    ["score", "width", "height", "depth"]
    + [f"r{i}{j}" for i in range(3) for j in range(3)]
    + ["tx", "ty", "tz", "object_id"]
)


@dataclass
class GraspArray:
    """Thin wrapper over a float32 (N, 17) array in GraspNet's layout."""

    array: np.ndarray

    def __post_init__(self):
        a = np.asarray(self.array)
        if a.ndim == 1 and a.size == 0:
            a = a.reshape(0, GRASP_COLUMNS)
        if a.ndim != 2 or a.shape[1] != GRASP_COLUMNS:
            raise ValueError(f"grasp array must have shape (N, 17), got {a.shape}")
        self.array = np.ascontiguousarray(a, dtype=np.float32)

    @classmethod
    def empty(cls) -> GraspArray:
        return cls(np.zeros((0, GRASP_COLUMNS), np.float32))

    @classmethod
    def from_components(
        cls,
        rotations: np.ndarray,
        translations: np.ndarray,
        widths: np.ndarray | float,
        *,
        depths: np.ndarray | float = 0.02,
        heights: np.ndarray | float = 0.02,
        scores: np.ndarray | float = 0.0,
        object_ids: np.ndarray | float = -1,
    ) -> GraspArray:
        rotations = np.asarray(rotations, np.float64).reshape(-1, 3, 3)
        n = len(rotations)
        a = np.zeros((n, GRASP_COLUMNS), np.float32)
        a[:, COL_SCORE] = scores
        a[:, COL_WIDTH] = widths
        a[:, COL_HEIGHT] = heights
        a[:, COL_DEPTH] = depths
        a[:, COL_ROT] = rotations.reshape(n, 9)
        a[:, COL_TRANS] = np.asarray(translations).reshape(n, 3)
        a[:, COL_OBJECT] = object_ids
        return cls(a)

    def __len__(self) -> int:
        return len(self.array)

    def __getitem__(self, idx) -> GraspArray:
        return GraspArray(np.atleast_2d(self.array[idx]).reshape(-1, GRASP_COLUMNS))

    @property
    def scores(self) -> np.ndarray:
        return self.array[:, COL_SCORE]

    @property
    def widths(self) -> np.ndarray:
        return self.array[:, COL_WIDTH]

    @property
    def heights(self) -> np.ndarray:
        return self.array[:, COL_HEIGHT]

    @property
    def depths(self) -> np.ndarray:
        return self.array[:, COL_DEPTH]

    @property
    def rotations(self) -> np.ndarray:
        """(N, 3, 3) rotations; columns are approach, closing, height axes."""
        return self.array[:, COL_ROT].reshape(-1, 3, 3)

    @property
    def translations(self) -> np.ndarray:
        return self.array[:, COL_TRANS]

    @property
    def object_ids(self) -> np.ndarray:
        return self.array[:, COL_OBJECT]

    @property
    def approaches(self) -> np.ndarray:
        return self.rotations[:, :, 0]

    def concat(self, other: GraspArray) -> GraspArray:
        return GraspArray(np.concatenate([self.array, other.array], axis=0))

    def transformed(self, T: np.ndarray) -> GraspArray:
        """The same grasps expressed in another frame: T maps current-frame points to the new frame."""
        T = np.asarray(T, np.float64)
        out = self.array.copy()
        R = T[:3, :3] @ self.rotations.astype(np.float64)
        out[:, COL_ROT] = R.reshape(-1, 9)
        out[:, COL_TRANS] = self.translations @ T[:3, :3].T + T[:3, 3]
        return GraspArray(out)

    def validate(self, atol: float = 1e-3) -> np.ndarray:
        """Boolean mask of rows that are finite with proper rotations (orthonormal, det +1)."""
        a = self.array.astype(np.float64)
        finite = np.isfinite(a).all(axis=1)
        R = np.where(finite[:, None, None], a[:, COL_ROT].reshape(-1, 3, 3), np.eye(3))
        ortho = np.abs(R @ R.transpose(0, 2, 1) - np.eye(3)).max(axis=(1, 2)) < atol
        det = np.abs(np.linalg.det(R) - 1.0) < atol
        return finite & ortho & det
