"""The physics judge of the cell (`gtg-data cell --judge physics`): the chosen grasp is executed in MuJoCo
on the scene as it is now. The hand descends from the plan's approach height, closes with the set grip
force and lifts by the plan's lift height; a lifted object leaves the scene, the others settle (toppled
objects stay toppled, objects pushed off the table are gone) and the scene's poses are updated, so the
next capture renders the new scene. Independent of the relabeller that produced the training labels."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from gtg_data.cell.judge import Judgement
from gtg_data.grasp import GraspArray
from gtg_data.sim.config import SimConfig, TrialConfig


@dataclass(frozen=True, kw_only=True)
class PhysicsJudgeConfig:
    """The cell's physics [design choices]; trial backoff and lift come from the robot's ToolConfig."""

    sim: SimConfig = field(default_factory=SimConfig)
    friction: float = 0.8  # one friction for the cell (rubber finger pads on household objects: ~0.5-1)
    settle_time: float = 0.5  # s the scene settles after an execution (hand away)
    record_period: float = 0.02  # s between logged samples of object poses and joint states
    fell_below: float = 0.1  # m below the table top: the object left the table

    def __post_init__(self):
        if not self.friction > 0:
            raise ValueError(f"PhysicsJudgeConfig.friction must be > 0, got {self.friction}")


Sample = Callable[[float, dict, dict, np.ndarray], None]  # (sim time s, object poses, joint state, hand pose)


class PhysicsJudge:
    """Keeps the decomposed bodies of the catalogue; `execute` runs one grasp and updates the CellScene."""

    name = "physics"

    def __init__(self, config: PhysicsJudgeConfig = PhysicsJudgeConfig(), tool=None):
        from gtg_data.robot.plan import ToolConfig

        self.config = config
        self.tool = tool or ToolConfig()
        self._bodies: dict[int, object] = {}

    def _body(self, obj, pose):
        from gtg_data.sim.bodies import body_from_mesh

        if obj.object_id not in self._bodies:
            s = self.config.sim
            self._bodies[obj.object_id] = body_from_mesh(obj.object_id, obj.mesh, np.eye(4), density=s.world.density,
                                                         decomp=s.decomp, name=obj.name)
        p = self._bodies[obj.object_id]
        return dataclasses.replace(p, pose=np.asarray(pose, np.float64))

    def trial_config(self) -> TrialConfig:
        return dataclasses.replace(self.config.sim.trial, backoff=self.tool.approach_height, lift=self.tool.lift_height)

    def execute(self, grasp: GraspArray, scene, on_sample: Sample | None = None) -> Judgement:
        """Execute `grasp` (base frame) on `scene` (CellScene, changed in place); the outcome as a Judgement."""
        from gtg_data.labels import assign_objects
        from gtg_data.sim.trial import OUTCOME_SUCCESS, run_trial
        from gtg_data.sim.world import SimWorld

        if len(grasp) != 1:
            raise ValueError(f"PhysicsJudge.execute expects one grasp, got {len(grasp)}")
        if len(scene) == 0:
            return Judgement(success=False, reason="empty scene", object_id=-1, contact_width=0.0, label={})
        c, s = self.config, self.config.sim
        target = int(scene.object_ids[int(assign_objects(grasp.translations, scene.scene_model())[0])])
        world = SimWorld([self._body(o, o.pose) for o in scene.objects], scene.config.table_to_base, hand=s.hand,
                         world=s.world)
        world.settle(c.friction)
        every = max(1, int(round(c.record_period / (world.model.opt.timestep * s.trial.control_period))))
        tick = [0]
        t_base = [0.0]

        def record(w, phase):
            tick[0] += 1
            if on_sample is not None and tick[0] % every == 0:
                on_sample(t_base[0] + float(w.data.time), w.object_poses(), w.joint_state() | {"phase": phase},
                          w.hand_pose())

        r = run_trial(world, grasp.rotations[0], grasp.translations[0], width=float(grasp.widths[0]),
                      depth=float(grasp.depths[0]), target_id=target, friction=c.friction, config=self.trial_config(),
                      recorder=record)
        t_base[0] = float(world.data.time)
        # the hand goes away and opens; a lifted object leaves with it; the rest settles
        success = r.outcome == OUTCOME_SUCCESS
        i_target = world.index_of(target)
        world.park_hand()
        if success:
            far = np.eye(4)
            far[:3, 3] = world.park_position + np.array([10.0, 0.0, 0.0])
            world.set_object_pose(i_target, far)
        world.data.time = 0.0
        n = max(1, int(round(c.settle_time / (world.model.opt.timestep * s.trial.control_period))))
        for _ in range(n):
            world.mj.mj_step(world.model, world.data, nstep=int(s.trial.control_period))
            record(world, "settle")
        poses = world.object_poses()
        table_z = float(scene.config.table_z)
        fell = []
        for o in list(scene.objects):
            if success and o.object_id == target:
                continue
            T = poses[o.object_id]
            if T[2, 3] < table_z - c.fell_below:
                fell.append(o.object_id)
            o.pose = T
        if success:
            scene.remove(target)
        for oid in fell:
            scene.remove(oid)
        label = {"judge": "physics", "friction": c.friction, **{k: v for k, v in r.to_dict().items()
                                                                 if k not in ("success", "friction", "target_id")}}
        if fell:
            label["fell_off_table"] = fell
        reason = "success" if success else {
            "collision_approach": f"collision at approach ({r.hit or 'hand'})",
            "no_contact": "closed without gripping the object",
            "slipped": f"slipped (object rose {100 * r.rise:.1f} cm of {100 * self.tool.lift_height:.0f})",
        }.get(r.outcome, r.outcome)
        return Judgement(success=success, reason=reason, object_id=target, contact_width=float(r.grip_width),
                         label=label)
