"""The clearing session of the 4-DoF cell (paper sec:realworld_pipeline): per scene, repeat
capture -> candidates -> scores -> best reachable grasp -> execution -> outcome until the table is clear
or a limit is hit; everything is logged to one MCAP file; the result is table:robotics_experiments."""

from __future__ import annotations

import json
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

import gtg_data
from gtg_data.capture.cloud import CloudProcessConfig
from gtg_data.capture.kinect import KinectV1Config
from gtg_data.capture.simulated import SimulatedKinect
from gtg_data.cell.judge import judge_grasp
from gtg_data.cell.physics import PhysicsJudgeConfig
from gtg_data.cell.pipeline import PolicyConfig, plan_attempt
from gtg_data.cell.scene import Catalogue, CellSceneConfig
from gtg_data.config import config_hash, to_dict
from gtg_data.progress import progress
from gtg_data.robot.delta import DeltaGeometry
from gtg_data.robot.driver import SimulatedDeltaDriver, execute_plan
from gtg_data.robot.plan import ToolConfig, plan_topdown_grasp
from gtg_data.sessions.writer import SessionWriter

log = logging.getLogger(__name__)

CELL_ROBOT_SCALE = 2.0  # [design choice] the tutorial Delta of robot.md §4 scaled x2 reaches a 0.19 m radius at table height


def _default_topdown():
    from gtg_data.candidates import TopDownConfig

    return TopDownConfig()


@dataclass(frozen=True, kw_only=True)
class CellConfig:
    """Everything that defines a simulated cell session (logged as metadata, hashed)."""

    scene: CellSceneConfig = field(default_factory=CellSceneConfig)
    camera: KinectV1Config = field(default_factory=lambda: KinectV1Config(near_m=0.5))  # cell camera ~0.55-0.8 m
    cloud: CloudProcessConfig = field(default_factory=CloudProcessConfig)
    topdown: object = field(default_factory=_default_topdown)  # gtg_data.candidates.TopDownConfig
    geometry: DeltaGeometry = field(default_factory=lambda: DeltaGeometry().scaled(CELL_ROBOT_SCALE))
    tool: ToolConfig = field(default_factory=ToolConfig)
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    gripper: str = "evaluator"  # gripper model of the outcome physics (and of the heuristic scorer)
    judge: str = "analytic"  # "analytic": the relabeller's physics (labels); "physics": MuJoCo execution (gtg_data.sim)
    physics: PhysicsJudgeConfig = field(default_factory=PhysicsJudgeConfig)  # used with judge = "physics"
    max_attempts: int | None = None  # per scene; None = 2 x the number of objects [design choice]


@dataclass(frozen=True, kw_only=True)
class SceneResult:
    scene: int
    objects: int
    successes: int
    attempts: int
    cleared: bool
    stop_reason: str

    def to_dict(self) -> dict:
        return dict(self.__dict__)


@dataclass(frozen=True, kw_only=True)
class CellReport:
    scenes: list[SceneResult]
    attempts: list[dict]  # one row per attempt
    mcap_path: Path | None = None
    scorer: str = ""

    @property
    def successes(self) -> int:
        return sum(s.successes for s in self.scenes)

    @property
    def total_attempts(self) -> int:
        return sum(s.attempts for s in self.scenes)

    @property
    def cleared(self) -> int:
        return sum(s.cleared for s in self.scenes)


def format_table(scenes: list[SceneResult], title: str = "table:robotics_experiments", partial: bool = False) -> str:
    """The paper's table: per scene #objects, successes, attempts; success rate; completion rate.

    partial: the log is incomplete (truncated/damaged): the table says so and no completion rate is given,
    since the session did not end where the log does."""
    succ = sum(s.successes for s in scenes)
    att = sum(s.attempts for s in scenes)
    clr = sum(s.cleared for s in scenes)
    if partial:
        title += " -- PARTIAL: the session log is incomplete, counts cover only what was read"
    lines = [title, f"{'Scene':>5}  {'#Objects':>8}  {'Success':>7}  {'Attempts':>8}"]
    lines += [f"{s.scene:>5}  {s.objects:>8}  {s.successes:>7}  {s.attempts:>8}" for s in scenes]
    sr = f"{succ} / {att} = {100.0 * succ / att:.0f}%" if att else "0 / 0 = n/a"
    cr = f"{clr} / {len(scenes)} = {100.0 * clr / len(scenes):.0f}%" if scenes else "0 / 0 = n/a"
    if partial:
        cr = "n/a (session incomplete)"
    lines += [f"Success Rate     {sr}", f"Completion Rate  {cr}"]
    return "\n".join(lines)


class _Clock:
    """Strictly increasing nanosecond clock (wall time, bumped so no two log events share a stamp)."""

    def __init__(self):
        self.last = 0

    def __call__(self) -> int:
        self.last = max(time.time_ns(), self.last + 1000)
        return self.last


def session_metadata(config: CellConfig, scorer, *, seed: int, num_scenes: int, objects) -> dict[str, dict]:
    cfg = to_dict(config)
    return {
        "gtg.session": {"software": f"gtg-data {gtg_data.__version__}", "seed": seed, "scenes": num_scenes,
                        "objects": list(objects), "config_hash": config_hash(cfg), "config": cfg,
                        "created_unix": time.time()},
        "gtg.robot": {"geometry": to_dict(config.geometry), "tool": to_dict(config.tool), "kind": "simulated Delta"},
        "gtg.calibration": {"camera_to_base": config.scene.camera_pose().tolist(),
                            "table_z": config.scene.table_z},
        "gtg.model": scorer.describe(),
    }


def run_cell(out_dir: str | Path, *, num_scenes: int = 5, seed: int = 0, scorer=None,
             config: CellConfig | None = None, show_progress: bool = True) -> CellReport:
    """Run a simulated clearing session of `num_scenes` scenes; writes OUT/session.mcap and OUT/attempts.parquet.

    Everything about the scenes, the objects per scene included (config.scene.min_objects..max_objects),
    comes from `config`; it is read, never changed."""
    from gtg_data.cell.scoring import HeuristicConfig, HeuristicScorer

    config = config or CellConfig()
    if config.judge not in ("analytic", "physics"):
        raise ValueError(f"judge must be 'analytic' or 'physics', got {config.judge!r}")
    lo, hi = int(config.scene.min_objects), int(config.scene.max_objects)
    if num_scenes < 1:
        raise ValueError(f"--scenes must be >= 1, got {num_scenes}")
    scorer = scorer or HeuristicScorer(HeuristicConfig(gripper=config.gripper))
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    catalogue = Catalogue(config.scene)
    clock = _Clock()
    T_cam = config.scene.camera_pose()
    camera = SimulatedKinect(T_cam, config=config.camera, seed=seed, clock=clock)
    driver = SimulatedDeltaDriver(geometry=config.geometry, tool=config.tool, clock=clock)
    results: list[SceneResult] = []
    rows: list[dict] = []
    physics = None
    if config.judge == "physics":
        from gtg_data.cell.physics import PhysicsJudge

        physics = PhysicsJudge(config.physics, config.tool)
    mcap_path = out / "session.mcap"
    with SessionWriter(mcap_path) as writer:
        for name, md in session_metadata(config, scorer, seed=seed, num_scenes=num_scenes, objects=(lo, hi)).items():
            writer.metadata(name, md)
        writer.flush()
        for scene_no in progress(range(1, num_scenes + 1), total=num_scenes, desc="cell scenes", disable=not show_progress or None):
            scene = catalogue.make_scene(rng)
            writer.metadata(f"gtg.scene.{scene_no}", {"objects": scene.summary()})
            res = _run_scene(scene_no, scene, camera, driver, scorer, writer, config, clock, seed, rows, physics)
            results.append(res)
            writer.log_scene_summary(clock(), res.to_dict())
            writer.flush()
            log.info("scene %d: %d objects, %d/%d successes, %s", scene_no, res.objects, res.successes,
                     res.attempts, res.stop_reason)
    _write_attempts(out / "attempts.parquet", rows)
    report = CellReport(scenes=results, attempts=rows, mcap_path=mcap_path, scorer=scorer.name)
    (out / "table.txt").write_text(format_table(results) + f"\nscorer: {scorer.name}\njudge: {config.judge}\n")
    return report


def _run_scene(scene_no, scene, camera, driver, scorer, writer: SessionWriter, config: CellConfig, clock, seed, rows,
               physics=None):
    n_objects = len(scene)
    limit = config.max_attempts if config.max_attempts is not None else 2 * n_objects
    attempts = successes = 0
    failed: list[np.ndarray] = []
    stop = "attempt limit reached"
    while len(scene) > 0 and attempts < limit:
        camera.set_scene(*scene.render_inputs())
        cap = camera.capture()
        writer.log_capture(cap)
        plan = plan_attempt(cap, scorer=scorer, table_z=config.scene.table_z, cloud_config=config.cloud,
                            topdown_config=config.topdown, geometry=config.geometry, tool=config.tool,
                            policy=config.policy, failed=np.array(failed).reshape(-1, 17),
                            seed=_attempt_seed(seed, scene_no, attempts + 1))
        ns = clock()
        writer.log_cloud(plan.cloud, ns)
        writer.log_candidates(plan.grasps, plan.scores, plan.executable, ns=ns, scene=scene_no, attempt=attempts + 1,
                              capture_index=cap.index, scorer=scorer.name, chosen_index=plan.chosen_index)
        if plan.chosen_index < 0:
            stop = "no executable candidate"
            writer.flush()
            break
        attempts += 1
        grasp = plan.chosen
        motion = plan_topdown_grasp(grasp, geometry=config.geometry, tool=config.tool)
        before = len(scene)
        if physics is not None:  # executes in MuJoCo and updates the scene (removal, settled poses)
            verdict = physics.execute(grasp, scene, on_sample=_sim_logger(writer, clock, attempts))
        else:
            verdict = judge_grasp(grasp, scene, gripper=config.gripper)

        def before_close(v=verdict):
            driver.contact_width = v.contact_width

        def on_command(name, theta, yaw, m=motion, a=attempts):
            writer.log_joint_command(clock(), attempt=a, waypoint=name, theta=theta, yaw=yaw, xyz=m.xyz[list(m.names).index(name)])

        execute_plan(driver, motion, on_command=on_command, on_state=lambda st, a=attempts: writer.log_joint_state(st, a),
                     on_gripper=lambda st, a=attempts: writer.log_gripper(st, a), before_close=before_close)
        if verdict.success:
            successes += 1
            if physics is None:
                scene.remove(verdict.object_id)
        else:
            failed.append(grasp.array[0].copy())
        payload = {"scene": scene_no, "attempt": attempts, "capture_index": cap.index,
                   "chosen_index": plan.chosen_index, "grasp": grasp.array[0].astype(float).tolist(),
                   "score": float(plan.scores[plan.chosen_index]), "success": verdict.success,
                   "reason": verdict.reason, "object_id": verdict.object_id, "objects_before": before,
                   "objects_remaining": len(scene), "label": verdict.label}
        writer.log_outcome(clock(), payload)
        rows.append({k: v for k, v in payload.items() if k not in ("grasp", "label")} | {
            "generated": plan.meta["generated"], "executable": plan.meta["executable"], "scored": plan.meta["scored"],
            "label": json.dumps(verdict.label)})
        writer.flush()
    if len(scene) == 0:
        stop = "cleared"
    return SceneResult(scene=scene_no, objects=n_objects, successes=successes, attempts=attempts,
                       cleared=len(scene) == 0, stop_reason=stop)


def _sim_logger(writer: SessionWriter, clock, attempt: int):
    """Logs the simulated execution: object poses and the hand as FrameTransforms, joint states as JSON, at
    log times = the attempt's start + simulated time (the clock is moved past the last one)."""
    start = clock()

    def on_sample(sim_time: float, poses: dict, joints: dict, hand: np.ndarray) -> None:
        ns = start + int(round(sim_time * 1e9))
        writer.log_sim_state(ns, attempt=attempt, poses=poses, joints=joints, hand=hand)
        clock.last = max(clock.last, ns)

    return on_sample


def _attempt_seed(seed: int, scene: int, attempt: int) -> int:
    """Seed of the candidate subsample of one attempt (the replay recomputes it from the log)."""
    return int(np.random.SeedSequence([seed, scene, attempt]).generate_state(1)[0])


def _write_attempts(path: Path, rows: list[dict]) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    cols = ["scene", "attempt", "capture_index", "chosen_index", "score", "success", "reason", "object_id",
            "objects_before", "objects_remaining", "generated", "executable", "scored", "label"]
    table = pa.table({c: [r[c] for r in rows] for c in cols}) if rows else pa.table({c: pa.array([], pa.string()) for c in cols})
    pq.write_table(table, path)
