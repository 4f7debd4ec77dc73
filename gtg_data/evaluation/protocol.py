"""The GraspNet-1Billion per-frame evaluation protocol (graspnet.md §c.1 steps 1-8, §c.2, §c.7, §c.8).

width clip -> NMS (3 cm / 30 deg, before assignment) -> nearest-model-point assignment -> top 10 per object
-> global top-50 cut keeping ties -> collision/empty (-1) -> force closure on {0.2, ..., 1.2} (-1 if none)
-> sort by confidence -> Precision@k, AP. The evaluator's quirks are mirrored by default; each flag in
EvalConfig switches one off.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from gtg_data.evaluation.ap import ap_summary, precision_matrix
from gtg_data.evaluation.dump import MAX_GRASPS
from gtg_data.grasp import COL_SCORE, COL_WIDTH, GraspArray
from gtg_data.labels.contacts import quantize_mu
from gtg_data.labels.gripper import load_gripper
from gtg_data.labels.physics import assign_objects, collision_and_empty, friction
from gtg_data.labels.scene import SceneModel
from gtg_data.labels.sdf_contacts import SdfContactConfig

log = logging.getLogger(__name__)


def _eval_grid() -> tuple[float, ...]:
    return (0.2, 0.4, 0.6, 0.8, 1.0, 1.2)


@dataclass(frozen=True, kw_only=True)
class EvalConfig:
    """Every number of the evaluator (graspnetAPI 1.2.11 defaults) and the switches for its quirks (§c.8)."""

    max_width: float = 0.1  # widths clipped to [0, 0.1] (§c.1 step 1)
    nms_translation: float = 0.03  # NMS translation threshold, metres, strict < (§c.2)
    nms_rotation_deg: float = 30.0  # NMS rotation threshold, degrees, strict < (§c.2)
    top_per_object: int = 10  # grasps kept per object after sorting by confidence (§c.1 step 4)
    top_k: int = 50  # ranks of Precision@k (§c.7)
    keep_ties: bool = True  # quirk 6: the top-50 cut keeps every grasp scoring >= the 50th (§c.1 step 5)
    mu_list: tuple[float, ...] = field(default_factory=_eval_grid)  # quirk 1: six values incl. 1.2 (§c.5, §c.7)
    ap_mu: tuple[float, ...] = (0.8, 0.4)  # the AP_mu columns reported (paper tables)
    voxel_size: float = 0.008  # model-point voxel size (§c.1)
    gripper: str = "evaluator"  # quirk 3: gripper model (§c.3; name or TOML path)
    empty_points: str = "all"  # quirk 5: "all" objects + table count as inner points; "object": own only
    contact_at_fingertip: bool = True  # quirk 7: contact line at t + d * approach; False: at t
    collided_in_ranking: bool = True  # quirk 2: collided/empty grasps keep their rank with score -1
    assign_max_distance: float | None = None  # quirk 4: None = no limit; else farther grasps get no object (-1)
    empty_frame: str = "zero"  # quirk 9: a frame with no grasps scores 0 with a warning ("error": raise)
    contacts: str = "sdf"  # force-closure contacts on textured.sdf as the evaluator finds them; "mesh": ray casting
    sdf: SdfContactConfig = field(default_factory=SdfContactConfig)  # the evaluator's SDF contact quirks (§c.5)
    max_grasps: int = MAX_GRASPS  # resource limit, not the evaluator's: a dump file of more rows is refused unread

    def __post_init__(self):
        object.__setattr__(self, "mu_list", tuple(float(x) for x in self.mu_list))
        if isinstance(self.sdf, dict):
            object.__setattr__(self, "sdf", SdfContactConfig(**self.sdf))
        if self.contacts not in ("sdf", "mesh"):
            raise ValueError(f"EvalConfig.contacts must be 'sdf' or 'mesh', got {self.contacts!r}")
        object.__setattr__(self, "ap_mu", tuple(float(x) for x in self.ap_mu))
        if not self.mu_list or any(m <= 0 for m in self.mu_list):
            raise ValueError(f"EvalConfig.mu_list must hold positive values, got {self.mu_list}")
        for name in ("top_k", "top_per_object"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"EvalConfig.{name} must be >= 1, got {getattr(self, name)}")
        if int(self.max_grasps) < 1:
            raise ValueError(f"EvalConfig.max_grasps must be >= 1, got {self.max_grasps}")
        if not self.max_width > 0:
            raise ValueError(f"EvalConfig.max_width must be > 0, got {self.max_width}")
        if self.empty_points not in ("all", "object"):
            raise ValueError(f"EvalConfig.empty_points must be 'all' or 'object', got {self.empty_points!r}")
        if self.empty_frame not in ("zero", "error"):
            raise ValueError(f"EvalConfig.empty_frame must be 'zero' or 'error', got {self.empty_frame!r}")


@dataclass(frozen=True, kw_only=True)
class FrameResult:
    """Per-frame outcome: the (top_k, M) precision matrix, AP figures and counts."""

    precision: np.ndarray
    summary: dict[str, float]
    num_input: int
    num_after_nms: int
    num_evaluated: int
    num_collision: int
    num_empty: int
    mu_scores: np.ndarray  # friction scores of the evaluated grasps in ranking order (-1 = failure)
    confidences: np.ndarray
    object_ids: np.ndarray
    warnings: list[str] = field(default_factory=list)

    def to_dict(self) -> dict:
        return {
            **self.summary,
            "precision": np.round(self.precision, 8).tolist(),
            "num_input": self.num_input,
            "num_after_nms": self.num_after_nms,
            "num_evaluated": self.num_evaluated,
            "num_collision": self.num_collision,
            "num_empty": self.num_empty,
            "mu_scores": [float(x) for x in self.mu_scores],
            "confidences": [float(x) for x in self.confidences],
            "object_ids": [int(x) for x in self.object_ids],
            "warnings": list(self.warnings),
        }


def _grasp_nms(array: np.ndarray, translation: float, rotation: float) -> np.ndarray:
    from gtg_data.candidates.nms import grasp_nms

    return grasp_nms(array, translation, rotation)


def top_per_group(groups: np.ndarray, scores: np.ndarray, k: int) -> np.ndarray:
    """Indices of the k best (descending score, stable) rows of every group, groups in ascending order."""
    order = np.lexsort((-scores.astype(np.float64), groups))
    g = groups[order]
    start = np.searchsorted(g, g, side="left")
    rank = np.arange(len(g)) - start
    return order[rank < k]


def cut_top_k(scores: np.ndarray, k: int, keep_ties: bool) -> np.ndarray:
    """Rows kept by the global top-k cut: score >= the k-th best (ties kept), or exactly the best k."""
    if len(scores) == 0:
        return np.zeros(0, np.int64)
    order = np.argsort(-scores.astype(np.float64), kind="stable")
    if not keep_ties:
        return np.sort(order[:k])
    thresh = scores[order[min(k, len(scores)) - 1]]
    return np.nonzero(scores >= thresh)[0]


def _empty_result(config: EvalConfig, n_input: int, warning: str) -> FrameResult:
    if config.empty_frame == "error":
        raise ValueError(warning)
    log.warning(warning)
    z = np.zeros((config.top_k, len(config.mu_list)))
    e = np.zeros(0)
    return FrameResult(precision=z, summary=ap_summary(z, config.mu_list, config.ap_mu), num_input=n_input,
                       num_after_nms=0, num_evaluated=0, num_collision=0, num_empty=0, mu_scores=e, confidences=e,
                       object_ids=np.zeros(0, np.int64), warnings=[warning])


def select_evaluated(a: np.ndarray, scene: SceneModel, config: EvalConfig):
    """Steps 2-5 on width-clipped rows `a`: (NMS survivors as row indices in NMS order, the evaluated
    positions within them, object index of every survivor)."""
    keep = _grasp_nms(a, config.nms_translation, np.deg2rad(config.nms_rotation_deg))  # step 2
    t = a[keep, 13:16]
    obj = assign_objects(t, scene)  # step 3
    if config.assign_max_distance is not None:
        from scipy.spatial import cKDTree

        dist, _ = cKDTree(np.concatenate(scene.object_points)).query(t.astype(np.float64))
        obj = np.where(dist <= config.assign_max_distance, obj, -1)
    scores = a[keep, COL_SCORE]
    sel = top_per_group(obj, scores, config.top_per_object)  # step 4
    sel = sel[cut_top_k(scores[sel], config.top_k, config.keep_ties)]  # step 5
    return keep, sel, obj


def tie_warnings(a: np.ndarray, scene: SceneModel, config: EvalConfig, *, evaluated: np.ndarray,
                 name: str) -> list[str]:
    """Warnings when tied confidences decide the outcome. graspnetAPI sorts with C++ std::sort (NMS) and
    numpy's default argsort (top-k, ranking), both unstable; we sort stably. Rerunning steps 2-5 with the
    ties in reverse order shows how many evaluated grasps depend on that choice; ties inside the top-k
    ranking make P@k depend on the order of the tied grasps."""
    conf = a[:, COL_SCORE]
    if len(np.unique(conf)) == len(conf):
        return []
    out = []
    n = len(a)
    keep_r, sel_r, _ = select_evaluated(a[::-1], scene, config)
    other = n - 1 - keep_r[sel_r]
    changed = len(np.setxor1d(evaluated, other))
    if changed:
        out.append(f"{name}: tied confidences decide which grasps are evaluated: {changed} grasp(s) change when the "
                   f"ties are taken in another order (graspnetAPI's unstable sorts choose arbitrarily; ours are "
                   f"stable, first row first)")
    ranked = np.sort(conf[evaluated])[::-1][: config.top_k]
    _, counts = np.unique(ranked, return_counts=True)
    tied = int(counts[counts > 1].sum())
    if tied:
        out.append(f"{name}: {tied} of the top-{config.top_k} evaluated grasps share their confidence with another; "
                   f"their order within the ranking (and so P@k) is arbitrary in graspnetAPI")
    return out


def evaluate_frame(grasps: GraspArray | np.ndarray, scene: SceneModel, config: EvalConfig = EvalConfig(), *,
                   name: str = "frame") -> FrameResult:
    """Evaluate one frame's predicted grasps (camera frame of `scene`) with the GraspNet protocol."""
    g = grasps if isinstance(grasps, GraspArray) else GraspArray(np.asarray(grasps))
    n_input = len(g)
    if n_input == 0:
        return _empty_result(config, 0, f"{name}: no grasps; scored 0 (the official evaluator crashes here)")
    if len(scene) == 0:
        return _empty_result(config, n_input, f"{name}: the scene has no objects; scored 0")
    a = g.array.astype(np.float64)
    a[:, COL_WIDTH] = np.clip(a[:, COL_WIDTH], 0.0, config.max_width)  # step 1
    keep, sel, obj_all = select_evaluated(a, scene, config)  # steps 2-5
    n_nms = len(keep)
    warnings = tie_warnings(a, scene, config, evaluated=keep[sel], name=name)
    for w in warnings:
        log.warning(w)
    g = GraspArray(a[keep])
    scores = a[keep, COL_SCORE]
    g, obj, conf = g[sel], obj_all[sel], scores[sel]
    grip = load_gripper(config.gripper)
    collision, empty, _ = collision_and_empty(g, scene, grip, obj, empty_points=config.empty_points)  # step 6
    collision &= obj >= 0
    empty |= obj < 0
    ok = ~(collision | empty)
    mu = friction(g, scene, obj, todo=ok, contact_at_fingertip=config.contact_at_fingertip, contacts=config.contacts,
                  sdf_config=config.sdf)  # step 7
    mu_score = np.where(ok, quantize_mu(mu, config.mu_list), -1.0)
    order = np.argsort(-conf, kind="stable")  # step 8
    ranked = mu_score[order]
    if not config.collided_in_ranking:
        ranked = ranked[~(collision | empty)[order]]
    P = precision_matrix(ranked, config.mu_list, config.top_k)
    return FrameResult(
        precision=P,
        summary=ap_summary(P, config.mu_list, config.ap_mu),
        num_input=n_input,
        num_after_nms=n_nms,
        num_evaluated=len(sel),
        num_collision=int(collision.sum()),
        num_empty=int((empty & ~collision).sum()),
        mu_scores=mu_score[order],
        confidences=conf[order],
        object_ids=np.where(obj[order] >= 0, scene.object_ids[np.maximum(obj[order], 0)], -1),
        warnings=warnings,
    )
