"""Running counts of one mismatch run: confusion matrices, per-object and per-part shares, histograms.

Each task fills a `MismatchStats` from its grasps and returns it (small: counts only); the client merges
them, so the summary and the figures never need the full table in memory.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from gtg_data.analysis.agreement import AGREEMENT_NAMES
from gtg_data.analysis.config import MismatchConfig
from gtg_data.label_classes import CLASS_COLLISION, CLASS_FEASIBLE, CLASS_NAMES

ORIGINAL_ROWS = ("scene_collision", "no_force_closure", "valid")  # rows of the 3 x 3 confusion matrix
RECOMPUTED_COLS = tuple(CLASS_NAMES[c] for c in sorted(CLASS_NAMES))  # collision (-1), low_quality (-0.5), feasible
HIST_RANGE = (-1.1, 1.1)  # value range of every histogram (scores and mu lie in [-1, 1])
OBJECT_FIELDS = ("grasps", "orig_valid", "orig_valid_collision", "orig_valid_empty", "orig_valid_feasible")
NO_PART = ""  # part name of a grasp that collides with nothing


def original_row(orig_mu: np.ndarray, orig_collision: np.ndarray) -> np.ndarray:
    """Row of the confusion matrix: 0 scene-collided, 1 no force closure (mu <= 0), 2 valid."""
    return np.where(orig_collision, 0, np.where(orig_mu > 0, 2, 1)).astype(np.int8)


def original_score(orig_mu: np.ndarray, orig_collision: np.ndarray) -> np.ndarray:
    """GraspNet score as graspnet-baseline trains on it: 1.1 - mu if valid, 0 if scene-collided, -1 if mu <= 0."""
    return np.where(orig_collision, 0.0, np.where(orig_mu > 0, 1.1 - orig_mu, -1.0)).astype(np.float32)


def figure_x(orig_mu: np.ndarray, orig_collision: np.ndarray, x_axis: str) -> np.ndarray:
    """x of the mismatch figure: the GraspNet score ("score") or the raw friction coefficient ("mu")."""
    return original_score(orig_mu, orig_collision) if x_axis == "score" else np.asarray(orig_mu, np.float32)


@dataclass(kw_only=True)
class MismatchStats:
    """Counts over every grasp of a run (or of one task)."""

    config: MismatchConfig = field(default_factory=MismatchConfig)
    confusion: np.ndarray = None  # (3, 3) ORIGINAL_ROWS x recomputed class
    confusion_thresh: np.ndarray = None  # (2, 3) [invalid, valid with mu <= fric_thresh] x recomputed class
    per_object: dict = field(default_factory=dict)  # object id -> (5,) counts of OBJECT_FIELDS
    part_of_valid: dict = field(default_factory=dict)  # part name -> originally valid grasps colliding there
    part_all: dict = field(default_factory=dict)  # part name -> all recomputed collisions there
    hist2d: np.ndarray = None  # (hist_bins_x, hist_bins_y) counts of (figure x, recomputed score)
    label_hist: dict = field(default_factory=dict)  # camera -> (label_bins,) counts of the recomputed score
    skipped: list = field(default_factory=list)  # {"scene", "object_id", "reason"} (and "camera"/"frame")
    agreement: np.ndarray = None  # (len(AGREEMENT_NAMES),) rows per agreement class (analysis.agreement)
    valid_self_collision: int = 0  # originally valid grasps whose object-level 'collision' flag is set
    valid_self_collision_recomputed: int = 0  # ... and recomputed as colliding
    rows: int = 0
    units: int = 0
    seconds: float = 0.0

    def __post_init__(self):
        c = self.config
        if self.confusion is None:
            self.confusion = np.zeros((3, 3), np.int64)
        if self.confusion_thresh is None:
            self.confusion_thresh = np.zeros((2, 3), np.int64)
        if self.hist2d is None:
            self.hist2d = np.zeros((c.hist_bins_x, c.hist_bins_y), np.int64)
        if self.agreement is None:
            self.agreement = np.zeros(len(AGREEMENT_NAMES), np.int64)

    def _edges(self, n: int) -> np.ndarray:
        return np.linspace(*HIST_RANGE, n + 1)

    @property
    def x_edges(self) -> np.ndarray:
        return self._edges(self.config.hist_bins_x)

    @property
    def y_edges(self) -> np.ndarray:
        return self._edges(self.config.hist_bins_y)

    @property
    def label_edges(self) -> np.ndarray:
        return self._edges(self.config.label_bins)

    def update(self, camera: str, columns: dict[str, np.ndarray]) -> None:
        """Add grasps given as table columns (orig_mu, orig_collision, cls, score, collision, empty, part, object_id,
        optionally orig_self_collision and agreement)."""
        mu = np.asarray(columns["orig_mu"])
        coll = np.asarray(columns["orig_collision"], bool)
        cls = np.asarray(columns["cls"]).astype(np.int64)
        score = np.asarray(columns["score"], np.float64)
        collision = np.asarray(columns["collision"], bool)
        empty = np.asarray(columns["empty"], bool)
        part = np.asarray(columns["part"], object)
        obj = np.asarray(columns["object_id"]).astype(np.int64)
        self_coll = np.asarray(columns.get("orig_self_collision", np.zeros(len(mu), bool)), bool)
        n = len(mu)
        if n == 0:
            return
        row = original_row(mu, coll).astype(np.int64)
        np.add.at(self.confusion, (row, cls), 1)
        if "agreement" in columns:
            names, cnt = np.unique(np.asarray(columns["agreement"]).astype(str), return_counts=True)
            for name, c in zip(names.tolist(), cnt.tolist()):
                self.agreement[AGREEMENT_NAMES.index(name)] += int(c)
        valid = row == 2
        self.valid_self_collision += int(np.count_nonzero(valid & self_coll))
        self.valid_self_collision_recomputed += int(np.count_nonzero(valid & self_coll & collision))
        valid_t = valid & (mu <= self.config.fric_thresh)
        np.add.at(self.confusion_thresh, (valid_t.astype(np.int64), cls), 1)
        per = np.stack(
            [np.ones(n, bool), valid, valid & collision, valid & empty, valid & (cls == CLASS_FEASIBLE)], axis=1
        )
        ids, inv = np.unique(obj, return_inverse=True)
        sums = np.zeros((len(ids), per.shape[1]), np.int64)
        np.add.at(sums, inv, per.astype(np.int64))
        for i, oid in enumerate(ids.tolist()):
            self.per_object[oid] = self.per_object.get(oid, np.zeros(len(OBJECT_FIELDS), np.int64)) + sums[i]
        for target, sel in ((self.part_of_valid, valid & collision), (self.part_all, collision)):
            names, cnt = np.unique(part[sel].astype(str), return_counts=True)
            for name, c in zip(names.tolist(), cnt.tolist()):
                target[name] = target.get(name, 0) + int(c)
        x = figure_x(mu, coll, self.config.x_axis)
        h, _, _ = np.histogram2d(x, score, bins=[self.x_edges, self.y_edges])
        self.hist2d += h.astype(np.int64)
        lh, _ = np.histogram(np.clip(score, *HIST_RANGE), bins=self.label_edges)
        self.label_hist[camera] = self.label_hist.get(camera, np.zeros(self.config.label_bins, np.int64)) + lh
        self.rows += n

    def merge(self, other: MismatchStats) -> MismatchStats:
        """Add another task's counts into this one (in place); returns self."""
        self.confusion += other.confusion
        self.confusion_thresh += other.confusion_thresh
        self.hist2d += other.hist2d
        self.agreement += other.agreement
        for oid, v in other.per_object.items():
            self.per_object[oid] = self.per_object.get(oid, np.zeros(len(OBJECT_FIELDS), np.int64)) + v
        for mine, theirs in ((self.part_of_valid, other.part_of_valid), (self.part_all, other.part_all)):
            for k, v in theirs.items():
                mine[k] = mine.get(k, 0) + v
        for cam, v in other.label_hist.items():
            self.label_hist[cam] = self.label_hist.get(cam, np.zeros_like(v)) + v
        seen = {_skip_key(s) for s in self.skipped}
        self.skipped.extend(s for s in other.skipped if _skip_key(s) not in seen)
        self.valid_self_collision += other.valid_self_collision
        self.valid_self_collision_recomputed += other.valid_self_collision_recomputed
        self.rows += other.rows
        self.units += other.units
        self.seconds += other.seconds
        return self

    def summary(self) -> dict:
        """JSON-ready summary: confusion matrices, shares of originally valid grasps found colliding, skips."""
        conf = self.confusion
        valid_row = conf[2]
        invalid_row = conf[0] + conf[1]
        n_valid = int(valid_row.sum())
        valid_coll = sum(int(v[2]) for v in self.per_object.values())
        valid_empty = sum(int(v[3]) for v in self.per_object.values())

        def share(a, b):
            return float(a) / float(b) if b else None

        per_object = {}
        for oid in sorted(self.per_object):
            v = self.per_object[oid]
            d = {name: int(x) for name, x in zip(OBJECT_FIELDS, v)}
            d["share_valid_colliding"] = share(v[2], v[1])
            d["share_valid_empty"] = share(v[3], v[1])
            d["share_valid_feasible"] = share(v[4], v[1])
            per_object[str(oid)] = d
        return {
            "grasps": int(self.rows),
            "units": int(self.units),
            "task_seconds": float(self.seconds),
            "confusion": {
                "rows": ["invalid", "valid"],
                "cols": list(RECOMPUTED_COLS),
                "counts": [invalid_row.tolist(), valid_row.tolist()],
            },
            "confusion_detailed": {
                "rows": list(ORIGINAL_ROWS),
                "cols": list(RECOMPUTED_COLS),
                "counts": conf.tolist(),
            },
            "confusion_thresh": {
                "fric_thresh": self.config.fric_thresh,
                "rows": ["invalid", f"valid_mu_le_{self.config.fric_thresh:g}"],
                "cols": list(RECOMPUTED_COLS),
                "counts": self.confusion_thresh.tolist(),
            },
            "agreement": {
                "label_mu_grid": list(self.config.label_mu_grid),
                "pose_tolerance": self.config.pose_tolerance,
                "counts": {name: int(n) for name, n in zip(AGREEMENT_NAMES, self.agreement)},
                "disagree": int(self.agreement[AGREEMENT_NAMES.index("disagree")]),
            },
            "originally_valid": {
                "grasps": n_valid,
                "colliding": int(valid_coll),
                "empty": int(valid_empty),
                "recomputed_collision_class": int(valid_row[CLASS_COLLISION]),
                "share_colliding": share(valid_coll, n_valid),
                "share_empty": share(valid_empty, n_valid),
                "share_collision_class": share(valid_row[CLASS_COLLISION], n_valid),
                "share_feasible": share(valid_row[CLASS_FEASIBLE], n_valid),
                "colliding_by_part": dict(sorted(self.part_of_valid.items())),
                "share_colliding_by_part": {k: share(v, n_valid) for k, v in sorted(self.part_of_valid.items())},
                "self_collision_flag": int(self.valid_self_collision),
                "self_collision_flag_recomputed_colliding": int(self.valid_self_collision_recomputed),
            },
            "collisions_by_part": dict(sorted(self.part_all.items())),
            "per_object": per_object,
            "label_histogram": {
                "edges": self.label_edges.tolist(),
                "counts": {cam: v.tolist() for cam, v in sorted(self.label_hist.items())},
            },
            "skipped": sorted(self.skipped, key=lambda s: (s.get("scene", -1), s.get("object_id", -1))),
        }


def _skip_key(s: dict) -> tuple:
    return (s.get("scene"), s.get("object_id"), s.get("camera"), s.get("frame"), s.get("reason"))
