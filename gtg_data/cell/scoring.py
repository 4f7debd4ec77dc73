"""Grasp scorers of the cell: the trained GtG 2.0 ensemble (the real path) and a documented geometric
fallback that needs no model. Both map (base-frame cloud, candidates) -> one float32 score per candidate;
higher is better."""

from __future__ import annotations

import dataclasses
import hashlib
from abc import ABC, abstractmethod
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from gtg_data.errors import GtgDataError
from gtg_data.grasp import GraspArray


class Scorer(ABC):
    name: str = "scorer"

    @abstractmethod
    def score(self, points: np.ndarray, grasps: GraspArray) -> np.ndarray:
        """(N,) float32 scores of the candidates for the observed cloud (N,3), same frame."""

    def describe(self) -> dict:
        """Metadata written into the session (name, model hash, ...)."""
        return {"name": self.name}


@dataclass(frozen=True, kw_only=True)
class HeuristicConfig:
    """Fallback scorer: the judge's gripper boxes tested against the OBSERVED cloud [design choice]."""

    gripper: str = "evaluator"  # gripper model (labels.load_gripper) whose boxes are tested
    empty_min_points: int = 10  # fewer observed points between the jaws -> rejected (evaluator's empty rule)
    full_points: int = 200  # this many points between the jaws count as a full grasp (score saturates)
    tip_band: float = 0.01  # m: slab behind the fingertips (where the evaluator puts the contact line)
    full_tip_points: int = 40  # points in that slab for a full tip term
    tip_weight: float = 0.5  # weight of the tip term against the whole-jaw term
    balance_weight: float = 0.5  # penalty weight of an off-centre object along the closing axis
    collision_margin: float = 0.005  # m: fingers/palm grown by this for the test (the cloud misses hidden sides)
    chunk: int = 256  # grasps per vectorised block (memory), generic path
    cell: float = 0.002  # m, integral-volume cell of the top-down fast path (the cloud's 2 mm voxels)


class HeuristicScorer(Scorer):
    """Rank by the number of observed points between the jaws, after rejecting candidates whose fingers or
    palm contain observed points (collision) or whose jaws enclose too few (empty):

        score = (1 - tip_weight) min(n_inner / full_points, 1) + tip_weight min(n_tip / full_tip_points, 1)
                - balance_weight |mean y of inner points| / (w / 2)
        score = -1 for collision (boxes grown by collision_margin) or empty;
    n_tip counts the inner points within tip_band of the fingertips (where the contact line is).
    """

    name = "heuristic"

    def __init__(self, config: HeuristicConfig = HeuristicConfig()):
        from gtg_data.labels import load_gripper

        self.config = config
        self.gripper = load_gripper(config.gripper)

    def describe(self) -> dict:
        from gtg_data.config import to_dict

        return {"name": self.name, "config": to_dict(self.config)}

    def score(self, points, grasps):
        pts = np.asarray(points, np.float64).reshape(-1, 3)
        n = len(grasps)
        out = np.full(n, -1.0, np.float32)
        if n == 0 or len(pts) == 0:
            return out
        c = self.config
        a = grasps.approaches.astype(np.float64)
        topdown = np.abs(a - [0.0, 0.0, -1.0]).max(axis=1) < 1e-5
        if topdown.any():
            yaw = grasp_yaw_of(grasps)
            key = np.round(np.rad2deg(yaw), 6)
            for k in np.unique(key[topdown]):
                sel = np.nonzero(topdown & (key == k))[0]
                out[sel] = self._score_topdown(pts, grasps[sel], float(np.deg2rad(k)))
        rest = np.nonzero(~topdown)[0]
        if len(rest):
            tree = cKDTree(pts)
            for s in range(0, len(rest), c.chunk):
                idx = rest[s: s + c.chunk]
                out[idx] = self._score_chunk(tree, pts, grasps[idx])
        return out

    def _bounds(self, w, d, h) -> np.ndarray:
        """(G, B+2, 6): collision boxes grown by the margin, the fingertip slab, then the inner region."""
        c = self.config
        b = self.gripper.all_bounds(w, d, h).copy()
        m = c.collision_margin
        b[:, :-1, 0::2] -= m
        b[:, :-1, 1::2] += m
        tip = b[:, -1:].copy()
        tip[:, 0, 0] = np.maximum(tip[:, 0, 0], tip[:, 0, 1] - c.tip_band)
        return np.concatenate([b[:, :-1], tip, b[:, -1:]], axis=1)

    def _combine(self, per_box: np.ndarray, y_sum: np.ndarray, w: np.ndarray) -> np.ndarray:
        c = self.config
        n_inner, n_tip = per_box[:, -1], per_box[:, -2]
        collided = per_box[:, :-2].sum(axis=1) > 0
        empty = n_inner < c.empty_min_points
        mean_y = y_sum / np.maximum(n_inner, 1)
        score = ((1 - c.tip_weight) * np.minimum(n_inner / c.full_points, 1.0)
                 + c.tip_weight * np.minimum(n_tip / c.full_tip_points, 1.0)
                 - c.balance_weight * np.abs(mean_y) / np.maximum(w / 2, 1e-6))
        return np.where(collided | empty, -1.0, score).astype(np.float32)

    def _score_topdown(self, pts: np.ndarray, g: GraspArray, yaw: float) -> np.ndarray:
        """Fast path for grasps approaching along -z with one yaw: in the frame (w, u, v) = (-z, p.y, p.zaxis)
        every gripper box is axis-aligned, so box counts are 8 lookups in an integral volume (cell-sized
        discretisation of the box faces)."""
        cs, sn = np.cos(yaw), np.sin(yaw)
        M = np.array([[0.0, 0.0, -1.0], [cs, sn, 0.0], [sn, -cs, 0.0]])  # rows: gripper x, y, z axes
        q_pts = pts @ M.T
        q_t = g.translations.astype(np.float64) @ M.T
        w, d, h = (g.widths.astype(np.float64), g.depths.astype(np.float64), g.heights.astype(np.float64))
        bounds = self._bounds(w, d, h)  # (G, B+2, 6) in gripper coordinates
        lo = bounds[..., 0::2] + q_t[:, None, :]  # (G, B+1, 3) absolute in the rotated frame
        hi = bounds[..., 1::2] + q_t[:, None, :]
        cell = self.config.cell
        # grid anchored on multiples of the cell, so a grasp's score does not depend on the other candidates
        origin = (np.floor(lo.min(axis=(0, 1)) / cell) - 1) * cell
        top = hi.max(axis=(0, 1)) + cell
        keep = np.all((q_pts > origin) & (q_pts < top), axis=1)
        qp = q_pts[keep]
        shape = np.ceil((top - origin) / cell).astype(np.int64) + 1
        idx = np.floor((qp - origin) / cell).astype(np.int64)
        lin = np.ravel_multi_index(idx.T, shape)
        size = int(np.prod(shape))
        count = np.bincount(lin, minlength=size).reshape(shape).astype(np.float64)
        ysum = np.bincount(lin, weights=qp[:, 1], minlength=size).reshape(shape)
        integ = [_integral(count), _integral(ysum)]
        # cells whose centre lies inside (lo, hi); integral index i+1 holds the sum of cells < =i
        i_lo = np.clip(np.floor((lo - origin) / cell - 0.5).astype(np.int64) + 1, 0, shape - 1)
        i_hi = np.clip(np.ceil((hi - origin) / cell - 0.5).astype(np.int64) - 1, -1, shape - 1)
        i_hi = np.maximum(i_hi, i_lo - 1)
        per_box = _box_sums(integ[0], i_lo, i_hi)
        y_abs = _box_sums(integ[1], i_lo[:, -1:], i_hi[:, -1:])[:, 0]
        y_sum = y_abs - per_box[:, -1] * q_t[:, 1]  # sum of (y - y_t) over inner points
        return self._combine(per_box, y_sum, w)

    def _score_chunk(self, tree, pts, g: GraspArray) -> np.ndarray:
        w, d, h = (g.widths.astype(np.float64), g.depths.astype(np.float64), g.heights.astype(np.float64))
        bounds = self._bounds(w, d, h)  # (G, B+2, 6): collision boxes, tip slab, inner region
        reach = self.gripper.reach(w, d, h) + self.config.collision_margin * np.sqrt(3.0)
        t = g.translations.astype(np.float64)
        R = g.rotations.astype(np.float64)
        lists = tree.query_ball_point(t, reach)
        counts = np.fromiter((len(x) for x in lists), np.int64, len(lists))
        gi = np.repeat(np.arange(len(g)), counts)
        pi = np.concatenate([np.asarray(x, np.int64) for x in lists]) if counts.sum() else np.zeros(0, np.int64)
        q = np.einsum("nij,ni->nj", R[gi], pts[pi] - t[gi])  # gripper frame: q = R^T (p - t)
        b = bounds[gi]  # (M, B+1, 6)
        inside = ((q[:, None, 0] > b[..., 0]) & (q[:, None, 0] < b[..., 1]) & (q[:, None, 1] > b[..., 2])
                  & (q[:, None, 1] < b[..., 3]) & (q[:, None, 2] > b[..., 4]) & (q[:, None, 2] < b[..., 5]))
        nb = bounds.shape[1]
        per_box = np.stack([np.bincount(gi, weights=inside[:, k], minlength=len(g)) for k in range(nb)], axis=1)
        y_sum = np.bincount(gi, weights=np.where(inside[:, -1], q[:, 1], 0.0), minlength=len(g))
        return self._combine(per_box, y_sum, w)


def grasp_yaw_of(grasps: GraspArray) -> np.ndarray:
    """Yaw of the closing axis about z (same as gtg_data.robot.grasp_yaw)."""
    R = grasps.rotations.astype(np.float64)
    return np.arctan2(R[:, 1, 1], R[:, 0, 1])


def _integral(vol: np.ndarray) -> np.ndarray:
    """Zero-padded 3-D cumulative sum: I[i,j,k] = sum of vol[:i, :j, :k]."""
    out = np.zeros(tuple(s + 1 for s in vol.shape), np.float64)
    out[1:, 1:, 1:] = vol.cumsum(0).cumsum(1).cumsum(2)
    return out


def _box_sums(integral: np.ndarray, i_lo: np.ndarray, i_hi: np.ndarray) -> np.ndarray:
    """Sums over inclusive cell ranges [i_lo, i_hi] (..., 3) from an integral volume; empty ranges give 0."""
    a, b = i_lo, i_hi + 1
    total = np.zeros(a.shape[:-1])
    for cx in (0, 1):
        for cy in (0, 1):
            for cz in (0, 1):
                sign = (-1) ** (3 - cx - cy - cz)
                x = b[..., 0] if cx else a[..., 0]
                y = b[..., 1] if cy else a[..., 1]
                z = b[..., 2] if cz else a[..., 2]
                total += sign * integral[x, y, z]
    return np.round(total, 9)


def _checkpoint_files(folder: Path) -> list[Path]:
    files = sorted(p for p in folder.iterdir() if p.is_file() and p.suffix in (".pt", ".pth", ".ckpt"))
    if not files:
        raise GtgDataError(f"{folder}: no model checkpoints (*.pt) found in the ensemble folder")
    return files


class EnsembleScorer(Scorer):
    """The GtG 2.0 path: one graph per candidate (gtg_data.graphs) scored by the trained GNN ensemble
    (mean of the members) through gtg_data.predict's scorer, so the cell scores exactly as `gtg-data
    predict` and as the models were trained (a run trained on inside-only graphs is scored inside-only)."""

    name = "ensemble"

    def __init__(self, ensemble_dir: str | Path, graph_config=None, batch_size: int | None = None,
                 device: str = "cpu"):
        from gtg_data.graphs import GraphConfig
        from gtg_data.model import load_ensemble
        from gtg_data.predict import PredictConfig, Predictor, graph_scorer

        folder = Path(ensemble_dir)
        if not folder.is_dir():
            raise GtgDataError(f"{folder}: ensemble folder not found")
        self.batch_size = batch_size
        self.device = device
        if (folder / "ensemble.json").is_file():
            # a `gtg-data train` run, loaded once by the resident Predictor: best checkpoint of every member,
            # the graph settings it was trained on, its inside_only setting, the scoring form for this machine
            self.predictor = Predictor(folder, device=device, config=PredictConfig(batch_size=batch_size))
            self.files = [folder / m["checkpoint"] for m in self.predictor.ensemble_json["members"]]
            self.ensemble = self.predictor.ensemble
            trained_graph = self.predictor.pipeline_config.graph
            self.inside_only = self.predictor.config.inside_only
            self._scorer = self.predictor.scorer
        else:  # a plain folder of checkpoints
            self.predictor = None
            self.files = _checkpoint_files(folder)
            self.ensemble = load_ensemble(self.files)
            trained_graph = GraphConfig()
            self.inside_only = False
            self._scorer = graph_scorer(self.ensemble, PredictConfig(batch_size=batch_size), device=device)
        # one process on the cell computer: let graph building use both cores (output is identical)
        self.graph_config = graph_config or dataclasses.replace(trained_graph, threads=2)
        h = hashlib.sha256()
        for f in self.files:
            h.update(f.read_bytes())
        self.model_hash = h.hexdigest()[:16]
        self.folder = folder

    def describe(self) -> dict:
        return {"name": self.name, "model_hash": self.model_hash, "folder": str(self.folder),
                "members": [f.name for f in self.files], "inside_only": self.inside_only}

    def predict_config(self):
        """The PredictConfig this scorer scores with (batch size, inside_only of the trained run)."""
        from gtg_data.predict import PredictConfig

        return PredictConfig(batch_size=self.batch_size, device=str(self.device), inside_only=self.inside_only,
                             max_nodes=self.graph_config.max_nodes)

    def score(self, points, grasps):
        from gtg_data.predict import score_candidates

        return score_candidates(points, grasps, self._scorer, graph_config=self.graph_config, config=self.predict_config())


def make_scorer(name: str = "auto", ensemble_dir: str | Path | None = None, heuristic: HeuristicConfig = HeuristicConfig()) -> Scorer:
    """'ensemble' (needs ensemble_dir), 'heuristic', or 'auto' (ensemble when a folder is given)."""
    if name == "auto":
        name = "ensemble" if ensemble_dir else "heuristic"
    if name == "ensemble":
        if not ensemble_dir:
            raise ValueError("scorer 'ensemble' needs an ensemble folder (--ensemble DIR)")
        return EnsembleScorer(ensemble_dir)
    if name == "heuristic":
        return HeuristicScorer(heuristic)
    raise ValueError(f"unknown scorer {name!r}; expected 'ensemble', 'heuristic' or 'auto'")
