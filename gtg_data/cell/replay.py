"""Replay a logged cell session: re-run candidate generation and scoring on every logged capture (with
the logged scorer or another ensemble) and compare each new choice with the logged one."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gtg_data.capture.cloud import CloudProcessConfig
from gtg_data.cell.pipeline import PolicyConfig, plan_attempt
from gtg_data.cell.session import SceneResult, _attempt_seed
from gtg_data.config import from_dict
from gtg_data.progress import progress
from gtg_data.robot.delta import DeltaGeometry
from gtg_data.robot.plan import ToolConfig, grasp_yaw
from gtg_data.sessions.reader import SessionLogError, capture_of_candidates, read_session


@dataclass(frozen=True, kw_only=True)
class ReplayTolerance:
    """When two grasps count as 'the same' [design choice]."""

    translation: float = 0.005  # m
    yaw_deg: float = 1.0  # deg, modulo 180 (symmetric jaws)


@dataclass(frozen=True, kw_only=True)
class AttemptComparison:
    scene: int
    attempt: int
    logged_index: int
    new_index: int
    same_grasp: bool
    translation_diff: float  # m between the logged and the new choice
    yaw_diff_deg: float
    logged_score: float
    new_score: float  # new scorer's score of the new choice
    new_score_of_logged: float  # new scorer's score of the logged choice
    logged_success: bool | None

    @property
    def score_change(self) -> float:
        return self.new_score_of_logged - self.logged_score


@dataclass(frozen=True, kw_only=True)
class ReplayReport:
    path: Path
    comparisons: list[AttemptComparison]
    scenes: list[SceneResult]
    notes: list[str] = field(default_factory=list)
    scorer: str = ""
    log: object = None  # the SessionLog replayed (its `complete`, `lost` and notes)

    @property
    def agreement(self) -> float:
        return float(np.mean([c.same_grasp for c in self.comparisons])) if self.comparisons else float("nan")


def _configs(meta: dict):
    from gtg_data.candidates import TopDownConfig

    cfg = (meta.get("gtg.session") or {}).get("config") or {}
    src = "session metadata"
    geometry = from_dict(DeltaGeometry, cfg.get("geometry"), f"{src}.geometry")
    tool = from_dict(ToolConfig, cfg.get("tool"), f"{src}.tool")
    cloud = from_dict(CloudProcessConfig, cfg.get("cloud"), f"{src}.cloud")
    topdown = from_dict(TopDownConfig, cfg.get("topdown"), f"{src}.topdown")
    policy = from_dict(PolicyConfig, cfg.get("policy"), f"{src}.policy")
    table_z = float((cfg.get("scene") or {}).get("table_z", (meta.get("gtg.calibration") or {}).get("table_z", 0.0)))
    return geometry, tool, cloud, topdown, policy, table_z, cfg


def scorer_from_metadata(meta: dict, ensemble_dir=None):
    """The scorer the session used (heuristic with its logged config), or an ensemble when a folder is given."""
    from gtg_data.cell.scoring import HeuristicConfig, make_scorer

    if ensemble_dir:
        return make_scorer("ensemble", ensemble_dir)
    model = meta.get("gtg.model") or {}
    name = model.get("name", "heuristic")
    if name == "ensemble":
        folder = model.get("folder")
        if folder and Path(folder).is_dir():
            return make_scorer("ensemble", folder)
        raise SessionLogError(Path(folder or "?"), "the session was scored by an ensemble that is not available "
                              "here; pass --ensemble DIR")
    return make_scorer("heuristic", heuristic=from_dict(HeuristicConfig, model.get("config"), "gtg.model.config"))


def _same(a, b, tol: ReplayTolerance):
    dt = float(np.linalg.norm(a.translations[0].astype(np.float64) - b.translations[0].astype(np.float64)))
    dy = float(np.rad2deg(abs(((grasp_yaw(a)[0] - grasp_yaw(b)[0]) + np.pi / 2) % np.pi - np.pi / 2)))
    return dt <= tol.translation and dy <= tol.yaw_deg, dt, dy


def replay_session(path: str | Path, ensemble_dir=None, *, tolerance: ReplayTolerance = ReplayTolerance(),
                   show_progress: bool = True) -> ReplayReport:
    log = read_session(path)
    captures = log.captures()
    if not captures:
        raise SessionLogError(path, "the session contains no captures (no /camera/depth/image_raw messages)"
                              + (f"; {log.notes[-1]}" if log.notes else ""))
    geometry, tool, cloud_cfg, topdown, policy, table_z, cfg = _configs(log.metadata)
    seed = int((log.metadata.get("gtg.session") or {}).get("seed", 0))
    scorer = scorer_from_metadata(log.metadata, ensemble_dir)
    calib = (log.metadata.get("gtg.calibration") or {}).get("camera_to_base")
    if calib is not None:  # the exact matrix (the /tf quaternion is rounded); used when they agree
        calib = np.asarray(calib, np.float64)
        captures = [dataclasses.replace(c, camera_to_base=calib.copy())
                    if c.camera_to_base is not None and np.abs(c.camera_to_base - calib).max() < 1e-6 else c
                    for c in captures]
    outcomes = {(int(o["scene"]), int(o["attempt"])): o for o in log.outcomes()}
    every = sorted(log.candidates(), key=lambda c: c.log_time)
    # the capture of each candidates message by log time: after a lost capture, the logged capture index
    # no longer counts the captures read back
    cap_of = dict(zip(map(id, every), capture_of_candidates(captures, every)))
    cands = [c for c in every if c.chosen_index >= 0]
    comps: list[AttemptComparison] = []
    failed: dict[int, list] = {}
    notes = list(log.notes)
    for lc in progress(cands, total=len(cands), desc="replay", disable=not show_progress or None):
        prior = np.array(failed.get(lc.scene, []), np.float32).reshape(-1, 17)
        out = outcomes.get((lc.scene, lc.attempt))
        logged = lc.grasps[lc.chosen_index]
        if out is not None and not out.get("success", False):  # later attempts avoid it, replayed or not
            failed.setdefault(lc.scene, []).append(logged.array[0].copy())
        i = cap_of[id(lc)]
        if i is None:
            notes.append(f"scene {lc.scene} attempt {lc.attempt}: capture {lc.capture_index} missing; skipped")
            continue
        plan = plan_attempt(captures[i], scorer=scorer, table_z=table_z, cloud_config=cloud_cfg,
                            topdown_config=topdown, geometry=geometry, tool=tool, policy=policy, failed=prior,
                            seed=_attempt_seed(seed, lc.scene, lc.attempt))
        if plan.chosen_index < 0:
            comps.append(AttemptComparison(
                scene=lc.scene, attempt=lc.attempt, logged_index=lc.chosen_index, new_index=-1, same_grasp=False,
                translation_diff=float("nan"), yaw_diff_deg=float("nan"), logged_score=float(lc.scores[lc.chosen_index]),
                new_score=float("nan"), new_score_of_logged=float("nan"),
                logged_success=None if out is None else bool(out["success"])))
            continue
        same, dt, dy = _same(logged, plan.chosen, tolerance)
        new_of_logged = float(scorer.score(plan.cloud, logged)[0])
        comps.append(AttemptComparison(
            scene=lc.scene, attempt=lc.attempt, logged_index=lc.chosen_index, new_index=plan.chosen_index,
            same_grasp=same, translation_diff=dt, yaw_diff_deg=dy, logged_score=float(lc.scores[lc.chosen_index]),
            new_score=float(plan.scores[plan.chosen_index]), new_score_of_logged=new_of_logged,
            logged_success=None if out is None else bool(out["success"])))
    scenes = summarise_outcomes(log)
    return ReplayReport(path=Path(path), comparisons=comps, scenes=scenes, notes=notes, scorer=scorer.name, log=log)


def summarise_outcomes(log) -> list[SceneResult]:
    """table:robotics_experiments rows from the logged outcomes (and scene summaries when present)."""
    summaries = {int(s["scene"]): s for s in log.scene_summaries()}
    per: dict[int, dict] = {}
    for o in log.outcomes():
        s = per.setdefault(int(o["scene"]), {"objects": int(o.get("objects_before", 0)), "succ": 0, "att": 0, "left": 0})
        s["att"] += 1
        s["succ"] += bool(o["success"])
        s["left"] = int(o["objects_remaining"])
        if s["att"] == 1:
            s["objects"] = int(o.get("objects_before", 0))
    out = []
    for sc in sorted(set(per) | set(summaries)):
        if sc in summaries:
            m = summaries[sc]
            out.append(SceneResult(scene=sc, objects=int(m["objects"]), successes=int(m["successes"]),
                                   attempts=int(m["attempts"]), cleared=bool(m["cleared"]),
                                   stop_reason=str(m.get("stop_reason", ""))))
        else:
            s = per[sc]
            out.append(SceneResult(scene=sc, objects=s["objects"], successes=s["succ"], attempts=s["att"],
                                   cleared=s["left"] == 0,
                                   stop_reason="cleared" if s["left"] == 0 else "incomplete (log ends)"))
    return out


def format_replay(report: ReplayReport) -> str:
    from gtg_data.cell.session import format_table

    lines = [f"replay of {report.path} with scorer '{report.scorer}'",
             f"{'scene':>5} {'att':>4} {'logged':>7} {'new':>7} {'same':>5} {'dt_mm':>7} {'dyaw':>6} {'score_log':>9} "
             f"{'score_new':>9} {'d_score':>8} {'outcome':>8}"]
    for c in report.comparisons:
        oc = "-" if c.logged_success is None else ("success" if c.logged_success else "fail")
        lines.append(f"{c.scene:>5} {c.attempt:>4} {c.logged_index:>7} {c.new_index:>7} {('yes' if c.same_grasp else 'no'):>5} "
                     f"{c.translation_diff * 1000:>7.1f} {c.yaw_diff_deg:>6.1f} {c.logged_score:>9.4f} {c.new_score:>9.4f} "
                     f"{c.score_change:>8.4f} {oc:>8}")
    n = len(report.comparisons)
    same = sum(c.same_grasp for c in report.comparisons)
    lines.append(f"same choice: {same} / {n}")
    partial = report.log is not None and not report.log.complete
    lines.append(format_table(report.scenes, "logged outcomes (table:robotics_experiments)", partial=partial))
    log_notes = set(report.log.notes) if partial else set()  # an incomplete log's notes go to stderr (CLI)
    lines += [f"note: {x}" for x in report.notes if x not in log_notes]
    return "\n".join(lines)
