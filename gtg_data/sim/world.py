"""SimWorld: one compiled MuJoCo model of a scene plus the hand, reused for every trial on that scene.

Per trial only model parameters change (friction, hand box sizes for the grasp's width and depth, hand
orientation), so the model is compiled once per scene; the settled scene state is computed once per
friction and restored before each trial (`reset`).
"""

from __future__ import annotations

import numpy as np

from gtg_data.errors import GtgDataError
from gtg_data.geometry import matrix_to_quat_wxyz
from gtg_data.sim.bodies import BodySpec
from gtg_data.sim.config import HandConfig, WorldConfig
from gtg_data.sim.mjcf import finger_travel, world_xml

OWNER_HAND = -2
OWNER_TABLE = -1


def _mujoco():
    try:
        import mujoco
    except ImportError as exc:  # pragma: no cover - mujoco is a dependency of the sim extra
        raise GtgDataError("the physics check needs the package 'mujoco' (pip install mujoco)") from exc
    return mujoco


class SimWorld:
    """Table (T_world<-table; None: no table), free objects and the hand in one MuJoCo model."""

    def __init__(self, bodies: list[BodySpec], table_pose: np.ndarray | None, *, hand: HandConfig = HandConfig(),
                 world: WorldConfig = WorldConfig()):
        mj = _mujoco()
        self.mj = mj
        self.bodies = list(bodies)
        self.hand = hand
        self.config = world
        self.table_pose = None if table_pose is None else np.asarray(table_pose, np.float64)
        self.xml = world_xml(self.bodies, self.table_pose, hand=hand, world=world)
        try:
            self.model = mj.MjModel.from_xml_string(self.xml)
        except ValueError as exc:
            raise GtgDataError(f"MuJoCo refused the scene model: {exc}") from exc
        self.data = mj.MjData(self.model)
        m = self.model
        self.object_ids = np.array([b.object_id for b in self.bodies], np.int64)
        self.body_ids = np.array([m.body(f"obj{b.object_id}").id for b in self.bodies], np.int64)
        self.qpos_adr = np.array([m.jnt_qposadr[m.joint(f"obj{b.object_id}").id] for b in self.bodies], np.int64)
        self.dof_adr = np.array([m.jnt_dofadr[m.joint(f"obj{b.object_id}").id] for b in self.bodies], np.int64)
        owner = np.full(m.ngeom, OWNER_TABLE, np.int64)
        body_index = {int(bid): i for i, bid in enumerate(self.body_ids)}
        hand_bodies = {m.body(n).id for n in ("wrist", "hand", "finger_l_body", "finger_r_body")}
        for g in range(m.ngeom):
            b = int(m.geom_bodyid[g])
            owner[g] = body_index.get(b, OWNER_HAND if b in hand_bodies else OWNER_TABLE)
        self.geom_owner = owner
        self.g_palm = m.geom("palm").id
        self.g_finger = (m.geom("finger_l").id, m.geom("finger_r").id)
        self.wrist_qadr = np.array([m.jnt_qposadr[m.joint(f"wrist_{a}").id] for a in "xyz"])
        self.wrist_dadr = np.array([m.jnt_dofadr[m.joint(f"wrist_{a}").id] for a in "xyz"])
        self.finger_qadr = np.array([m.jnt_qposadr[m.joint(f"finger_{s}").id] for s in "lr"])
        self.finger_dadr = np.array([m.jnt_dofadr[m.joint(f"finger_{s}").id] for s in "lr"])
        self.act_wrist = np.array([m.actuator(f"wrist_{a}").id for a in "xyz"])
        self.act_finger = np.array([m.actuator(f"finger_{s}").id for s in "lr"])
        self.hand_body = m.body("hand").id
        if hasattr(m, "geom_sameframe"):  # set_hand moves these geoms in their bodies: never treat them as
            m.geom_sameframe[[*self.g_finger, self.g_palm]] = 0  # sitting at the body frame (MuJoCo >= 3.1)
        self.travel = finger_travel(hand)
        self._settled: dict[float, object] = {}  # friction -> MjData snapshot of the settled scene
        self.friction = None

    def __len__(self) -> int:
        return len(self.bodies)

    def index_of(self, object_id: int) -> int:
        hits = np.nonzero(self.object_ids == int(object_id))[0]
        if len(hits) == 0:
            raise ValueError(f"object {object_id} is not in the simulated scene ({self.object_ids.tolist()})")
        return int(hits[0])

    # ------------------------------------------------------------------ parameters
    @property
    def park_position(self) -> np.ndarray:
        """Where the hand waits: park_height above the table centre (or the world origin)."""
        if self.table_pose is None:
            return np.array([0.0, 0.0, self.config.park_height])
        return self.table_pose[:3, 3] + np.array([0.0, 0.0, self.config.park_height])

    def set_friction(self, mu: float) -> None:
        """Sliding friction of every geom (MuJoCo takes the larger of the two geoms: contact mu = mu)."""
        self.model.geom_friction[:, 0] = float(mu)
        self.friction = float(mu)

    def set_hand(self, width: float, depth: float, rotation: np.ndarray) -> None:
        """Finger and palm boxes for a grasp of opening `width` and depth `depth`; hand orientation R (world)."""
        m, h = self.model, self.hand
        w = float(np.clip(width, 0.0, h.max_opening))
        d = float(depth)
        hx_f = (d + h.depth_base) / 2
        if not hx_f > 0:
            raise ValueError(f"grasp depth {d} leaves no finger (fingers run from -{h.depth_base} to depth)")
        hz = h.height / 2
        for g, sign in zip(self.g_finger, (-1.0, 1.0)):
            m.geom_size[g] = (hx_f, h.finger_width / 2, hz)
            m.geom_pos[g] = ((d - h.depth_base) / 2, sign * (w / 2 + h.finger_width / 2), 0.0)
        m.geom_size[self.g_palm] = (h.palm_thickness / 2, w / 2 + h.finger_width, hz)
        for g in (*self.g_finger, self.g_palm):
            m.geom_rbound[g] = float(np.linalg.norm(m.geom_size[g]))
            m.geom_aabb[g] = (0.0, 0.0, 0.0, *m.geom_size[g])
        m.body_quat[self.hand_body] = matrix_to_quat_wxyz(np.asarray(rotation, np.float64))
        self.opening = w

    # ------------------------------------------------------------------ state
    def park_hand(self) -> None:
        d = self.data
        d.qpos[self.wrist_qadr] = self.park_position
        d.qvel[self.wrist_dadr] = 0.0
        d.ctrl[self.act_wrist] = self.park_position
        d.qpos[self.finger_qadr] = 0.0
        d.qvel[self.finger_dadr] = 0.0
        d.ctrl[self.act_finger] = 0.0

    def settle(self, mu: float) -> None:
        """Bring the scene to rest at friction mu with the hand parked; computed once per mu, then restored
        from a full MjData snapshot (positions, velocities, warm start and which objects sleep)."""
        mj, d = self.mj, self.data
        key = round(float(mu), 9)
        self.set_friction(mu)
        if key not in self._settled:
            mj.mj_resetData(self.model, d)
            self.park_hand()
            n = int(round(self.config.settle_time / self.model.opt.timestep))
            if n > 0:
                mj.mj_step(self.model, d, nstep=n)
            self.park_hand()
            mj.mj_forward(self.model, d)
            snap = mj.MjData(self.model)
            mj.mj_copyData(snap, self.model, d)
            self._settled[key] = snap
        mj.mj_copyData(d, self.model, self._settled[key])
        d.time = 0.0

    def object_poses(self) -> dict[int, np.ndarray]:
        """Current T_world<-obj of every object (the body frame is the mesh's object frame)."""
        out = {}
        for oid, bid in zip(self.object_ids, self.body_ids):
            T = np.eye(4)
            T[:3, :3] = self.data.xmat[bid].reshape(3, 3)
            T[:3, 3] = self.data.xpos[bid]
            out[int(oid)] = T
        return out

    def object_com(self, index: int) -> np.ndarray:
        return self.data.xipos[self.body_ids[index]].copy()

    def set_object_pose(self, index: int, T: np.ndarray) -> None:
        a = self.qpos_adr[index]
        self.data.qpos[a:a + 3] = T[:3, 3]
        self.data.qpos[a + 3:a + 7] = matrix_to_quat_wxyz(T[:3, :3])
        self.data.qvel[self.dof_adr[index]:self.dof_adr[index] + 6] = 0.0

    def hand_pose(self) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = self.data.xmat[self.hand_body].reshape(3, 3)
        T[:3, 3] = self.data.xpos[self.hand_body]
        return T

    def joint_state(self) -> dict:
        """Wrist position (world) and finger travel, for logging."""
        d = self.data
        return {"wrist": d.qpos[self.wrist_qadr].tolist(), "fingers": d.qpos[self.finger_qadr].tolist(),
                "finger_force": d.actuator_force[self.act_finger].tolist(), "time": float(d.time)}

    def contacts(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(geom1, geom2, dist) of the active contacts."""
        n = self.data.ncon
        if n == 0:
            z = np.zeros(0, np.int64)
            return z, z, np.zeros(0)
        c = self.data.contact
        return np.asarray(c.geom1[:n]), np.asarray(c.geom2[:n]), np.asarray(c.dist[:n])
