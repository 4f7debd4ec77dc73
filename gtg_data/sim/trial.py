"""The grasp trial: open hand backed off along the approach, move in, close with the set grip force,
lift, hold (optionally shake). Success = the target object rose with the hand by at least
lift - max_slip. A hand contact deeper than `approach_penetration` or pushing harder than
`approach_force` before the jaws close aborts the trial as a collision at approach (a force-guarded
move: the object is never lifted).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from time import perf_counter

import numpy as np

from gtg_data.geometry import rotation_about_axis
from gtg_data.sim.config import TrialConfig
from gtg_data.sim.mjcf import overshoot
from gtg_data.sim.world import OWNER_HAND, OWNER_TABLE, SimWorld

OUTCOME_SUCCESS = "success"
OUTCOME_COLLISION = "collision_approach"  # the hand hit something before closing
OUTCOME_NO_CONTACT = "no_contact"  # the jaws closed without gripping the target (air, table, other objects)
OUTCOME_SLIPPED = "slipped"  # gripped, but the target did not rise with the hand
OUTCOMES = (OUTCOME_SUCCESS, OUTCOME_COLLISION, OUTCOME_NO_CONTACT, OUTCOME_SLIPPED)


@dataclass(frozen=True, kw_only=True)
class TrialResult:
    success: bool
    outcome: str  # one of OUTCOMES
    friction: float
    target_id: int  # object the grasp acts on (-1: none)
    rise: float  # m the target's centre of mass rose from the grip to the end
    slip: float  # m the target moved in the hand frame from the grip to the end
    contacts: int  # finger-target contacts after closing
    grip_width: float  # m between the finger pads after closing (0 when nothing stopped them)
    hit: str  # what the hand hit at approach: "table", "object <id>", "" when nothing
    penetration: float  # deepest hand contact before closing, m
    approach_force: float  # largest normal force on the hand before closing, N
    sim_time: float  # simulated seconds
    wall_time: float  # seconds of computing

    def to_dict(self) -> dict:
        return dict(self.__dict__)


Recorder = Callable[[SimWorld, str], None]  # called at control ticks with the phase name (logging)


def perturb(R: np.ndarray, t: np.ndarray, *, config: TrialConfig, rng: np.random.Generator | None):
    """The grasp pose with the seeded noise of the config (unchanged when both sigmas are 0)."""
    if rng is None or (config.pose_noise_translation <= 0 and config.pose_noise_rotation_deg <= 0):
        return R, t
    t = t + rng.normal(0.0, config.pose_noise_translation, 3)
    axis = rng.normal(size=3)
    angle = np.deg2rad(rng.normal(0.0, config.pose_noise_rotation_deg))
    return rotation_about_axis(axis / np.linalg.norm(axis), angle) @ R, t


class _Runner:
    """Stepping with the control period; contact bookkeeping against the target."""

    def __init__(self, world: SimWorld, config: TrialConfig, target: int, recorder: Recorder | None):
        self.w, self.c, self.target, self.rec = world, config, target, recorder
        self.k = int(config.control_period)
        self.dt = world.model.opt.timestep * self.k

    def ticks(self, duration: float) -> int:
        return max(1, int(round(duration / self.dt)))

    def step(self, phase: str) -> None:
        self.w.mj.mj_step(self.w.model, self.w.data, nstep=self.k)
        if self.rec is not None:
            self.rec(self.w, phase)

    def hand_hits(self) -> tuple[float, float, str]:
        """Deepest penetration and largest normal force of a hand contact with a non-hand geom, and what it hit."""
        g1, g2, dist = self.w.contacts()
        if len(dist) == 0:
            return 0.0, 0.0, ""
        o1, o2 = self.w.geom_owner[g1], self.w.geom_owner[g2]
        mine = np.nonzero((o1 == OWNER_HAND) ^ (o2 == OWNER_HAND))[0]
        if len(mine) == 0:
            return 0.0, 0.0, ""
        forces = np.empty(len(mine))
        buf = np.zeros(6)
        for j, i in enumerate(mine):  # the few hand contacts only
            self.w.mj.mj_contactForce(self.w.model, self.w.data, int(i), buf)
            forces[j] = abs(buf[0])
        j = int(np.argmax(forces))
        i = int(mine[j])
        other = int(o2[i] if o1[i] == OWNER_HAND else o1[i])
        what = "table" if other == OWNER_TABLE else f"object {int(self.w.object_ids[other])}"
        return float(max(0.0, -dist[mine].min())), float(forces[j]), what

    def finger_contacts(self) -> tuple[int, int]:
        """(number of finger-target contacts, number of fingers touching the target)."""
        g1, g2, _ = self.w.contacts()
        if len(g1) == 0 or self.target < 0:
            return 0, 0
        n, fingers = 0, 0
        for f in self.w.g_finger:
            hit = ((g1 == f) & (self.w.geom_owner[g2] == self.target)) | ((g2 == f) & (self.w.geom_owner[g1] == self.target))
            c = int(hit.sum())
            n += c
            fingers += c > 0
        return n, fingers


def run_trial(world: SimWorld, rotation, translation, *, width: float, depth: float, target_id: int,
              friction: float, config: TrialConfig = TrialConfig(), rng: np.random.Generator | None = None,
              recorder: Recorder | None = None, settle: bool = True) -> TrialResult:
    """One trial of the grasp (R, t, width, depth; world frame) on `world` at `friction`.

    settle=True restores the scene's settled state at this friction first (independent trials);
    settle=False starts from the world's current state (the cell's executions in sequence).
    """
    t0 = perf_counter()
    R = np.asarray(rotation, np.float64).reshape(3, 3)
    t = np.asarray(translation, np.float64).reshape(3)
    if not (np.allclose(R.T @ R, np.eye(3), atol=1e-3) and np.linalg.det(R) > 0):
        raise ValueError(f"grasp rotation is not a proper rotation matrix: {R.round(4).tolist()}")
    R, t = perturb(R, t, config=config, rng=rng)
    if settle:
        world.settle(friction)
    else:
        world.set_friction(friction)
    target = world.index_of(target_id) if target_id >= 0 and target_id in world.object_ids else -1
    world.set_hand(width, depth, R)
    d = world.data
    run = _Runner(world, config, target, recorder)
    approach = R[:, 0]
    start = t - config.backoff * approach
    d.qpos[world.wrist_qadr] = start
    d.qvel[world.wrist_dadr] = 0.0
    d.ctrl[world.act_wrist] = start
    d.qpos[world.finger_qadr] = 0.0
    d.qvel[world.finger_dadr] = 0.0
    d.ctrl[world.act_finger] = 0.0
    world.mj.mj_forward(world.model, d)
    sim0 = d.time

    grip = [0.0]

    def result(outcome, rise=0.0, slip=0.0, contacts=0, hit="", pen=0.0, force=0.0):
        return TrialResult(success=outcome == OUTCOME_SUCCESS, outcome=outcome, friction=float(friction),
                           target_id=int(target_id), rise=float(rise), slip=float(slip), contacts=int(contacts),
                           grip_width=float(grip[0]), hit=hit, penetration=float(pen), approach_force=float(force),
                           sim_time=float(d.time - sim0), wall_time=perf_counter() - t0)

    deepest, force, what = run.hand_hits()

    def blocked() -> bool:
        return deepest > config.approach_penetration or force > config.approach_force

    if blocked():
        return result(OUTCOME_COLLISION, hit=what, pen=deepest, force=force)
    # approach: the wrist target moves linearly from the backed-off pose to the grasp pose
    n = run.ticks(config.approach_time)
    for i in range(1, n + 1):
        d.ctrl[world.act_wrist] = start + (t - start) * (i / n)
        run.step("approach")
        pen, f, w = run.hand_hits()
        if f > force or pen > deepest:
            what = w
        deepest, force = max(deepest, pen), max(force, f)
        if blocked():
            return result(OUTCOME_COLLISION, hit=what, pen=deepest, force=force)
    # close: finger targets ramp to the centre plus the overshoot; the force limit sets the grip
    close_to = min(world.opening / 2 + overshoot(world.hand), world.travel)
    n = run.ticks(config.close_time)
    for i in range(1, n + 1):
        d.ctrl[world.act_finger] = close_to * (i / n)
        run.step("close")
    for _ in range(run.ticks(config.grip_settle_time) if config.grip_settle_time > 0 else 0):
        run.step("grip")
    contacts, fingers = run.finger_contacts()
    grip[0] = max(0.0, world.opening - float(d.qpos[world.finger_qadr].sum()))
    if target < 0 or fingers < 2:
        return result(OUTCOME_NO_CONTACT, contacts=contacts, hit=what, pen=deepest, force=force)
    com0 = world.object_com(target)
    H0 = world.hand_pose()
    local0 = H0[:3, :3].T @ (com0 - H0[:3, 3])
    # lift along world z
    lifted = t + np.array([0.0, 0.0, config.lift])
    n = run.ticks(config.lift_time)
    for i in range(1, n + 1):
        d.ctrl[world.act_wrist] = t + (lifted - t) * (i / n)
        run.step("lift")
    for _ in range(run.ticks(config.hold_time) if config.hold_time > 0 else 0):
        run.step("hold")
    if config.shake:
        for axis in (0, 1):
            n = run.ticks(config.shake_cycles / config.shake_frequency)
            for i in range(1, n + 1):
                off = np.zeros(3)
                off[axis] = config.shake_amplitude * np.sin(2 * np.pi * config.shake_frequency * i * run.dt)
                d.ctrl[world.act_wrist] = lifted + off
                run.step("shake")
        d.ctrl[world.act_wrist] = lifted
        for _ in range(run.ticks(0.1)):
            run.step("hold")
    com1 = world.object_com(target)
    H1 = world.hand_pose()
    slip = float(np.linalg.norm(H1[:3, :3].T @ (com1 - H1[:3, 3]) - local0))
    rise = float(com1[2] - com0[2])
    ok = rise >= config.lift - config.max_slip
    return result(OUTCOME_SUCCESS if ok else OUTCOME_SLIPPED, rise, slip, contacts, what, deepest, force)
