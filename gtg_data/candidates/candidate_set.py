"""CandidateSet: grasp candidates in GraspNet's (N, 17) form plus per-candidate provenance arrays."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from gtg_data.grasp import COLUMN_NAMES, GraspArray

# Provenance columns every CandidateSet carries (docs/ARCHITECTURE.md, candidates/).
PROVENANCE_DTYPES: dict[str, type] = {
    "sample_index": np.int32,  # index of the sample point in the prepared cloud (or the seed cell, top-down)
    "orientation_index": np.int16,  # GPG orientation k (or yaw index, top-down)
    "source": np.uint8,  # 0 raw cloud, 1 inpainted cloud
    "antipodal_half": np.bool_,  # GPG antipodal flag: at least one side viable
    "antipodal_full": np.bool_,  # GPG antipodal flag: both sides viable with >= min_viable points
    "gpg_width_raw": np.float32,  # GPG's width (extent along the approach, quirk 1), NaN if not GPG
    "object_width": np.float32,  # lateral extent of the closing-region points, NaN if not GPG
}
SOURCE_RAW = 0
SOURCE_INPAINTED = 1


def empty_provenance(extra: dict[str, type] | None = None) -> dict[str, np.ndarray]:
    """Zero-length provenance arrays of the contract columns (plus `extra` name -> dtype)."""
    cols = dict(PROVENANCE_DTYPES)
    cols.update(extra or {})
    return {k: np.zeros(0, dt) for k, dt in cols.items()}


@dataclass
class CandidateSet:
    """Candidates (GraspArray) and equally long provenance arrays (contract keys always present)."""

    grasps: GraspArray
    provenance: dict[str, np.ndarray] = field(default_factory=empty_provenance)

    def __post_init__(self):
        if not isinstance(self.grasps, GraspArray):
            self.grasps = GraspArray(self.grasps)
        n = len(self.grasps)
        missing = sorted(set(PROVENANCE_DTYPES) - set(self.provenance))
        if missing:
            raise ValueError(f"CandidateSet provenance lacks key(s) {missing}")
        prov = {}
        for key, values in self.provenance.items():
            arr = np.asarray(values)
            if key in PROVENANCE_DTYPES:
                arr = arr.astype(PROVENANCE_DTYPES[key], copy=False)
            if arr.shape != (n,):
                raise ValueError(f"CandidateSet provenance {key!r} has shape {arr.shape}, expected ({n},)")
            prov[key] = arr
        self.provenance = prov

    def __len__(self) -> int:
        return len(self.grasps)

    @classmethod
    def empty(cls, extra: dict[str, type] | None = None) -> CandidateSet:
        return cls(GraspArray.empty(), empty_provenance(extra))

    def take(self, idx) -> CandidateSet:
        """Subset (or reorder) by integer indices or a boolean mask."""
        idx = np.asarray(idx)
        if idx.dtype == bool:
            if idx.shape != (len(self),):
                raise ValueError(f"boolean index has shape {idx.shape}, expected ({len(self)},)")
            idx = np.flatnonzero(idx)
        idx = idx.astype(np.int64).reshape(-1)
        return CandidateSet(GraspArray(self.grasps.array[idx]), {k: v[idx] for k, v in self.provenance.items()})

    @classmethod
    def concat(cls, sets: list[CandidateSet]) -> CandidateSet:
        """Concatenate sets in order; they must carry the same provenance keys."""
        sets = list(sets)
        if not sets:
            return cls.empty()
        keys = list(sets[0].provenance)
        for s in sets[1:]:
            if set(s.provenance) != set(keys):
                raise ValueError(f"cannot concat CandidateSets with provenance keys {sorted(keys)} and {sorted(s.provenance)}")
        grasps = GraspArray(np.concatenate([s.grasps.array for s in sets], axis=0))
        return cls(grasps, {k: np.concatenate([s.provenance[k] for s in sets]) for k in keys})

    def to_arrow(self, include_grasps: bool = True):
        """pyarrow Table: one row per candidate, the provenance columns (and the 17 grasp columns)."""
        import pyarrow as pa

        cols = {}
        if include_grasps:
            for j, name in enumerate(COLUMN_NAMES):
                cols[name] = pa.array(self.grasps.array[:, j])
        for k, v in self.provenance.items():
            cols[k] = pa.array(v)
        return pa.table(cols)
