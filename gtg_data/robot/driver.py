"""Driver interface of the Delta robot + yaw gripper, a simulated driver, and plan execution.

A real driver subclasses `DeltaDriver` and implements the five abstract methods; nothing else in
gtg-data needs to change (the cell only talks to this interface). Commands are joint-space: three
motor angles (rad) and one gripper yaw (rad).
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from gtg_data.robot.delta import DeltaGeometry, check_joint_limits, forward_kinematics
from gtg_data.robot.plan import GraspPlan, ToolConfig


@dataclass(frozen=True, kw_only=True)
class DriverState:
    """Snapshot of the robot: joint angles, effector position (FK), yaw and gripper."""

    timestamp_ns: int
    theta: np.ndarray  # (3,) motor angles, rad
    xyz: np.ndarray  # (3,) effector centre in the base frame (forward kinematics)
    yaw: float  # gripper yaw, rad
    gripper_closed: bool
    gripper_width: float  # current opening, m
    holding: bool = False  # the gripper stopped on an object (width > closed width)


class DeltaDriver(ABC):
    """What the cell needs from a robot. Every method blocks until the motion is done (or raises)."""

    geometry: DeltaGeometry
    tool: ToolConfig

    @abstractmethod
    def move_joints(self, theta: np.ndarray) -> DriverState:
        """Move the three motors to theta (3,) rad; raise ReachabilityError before moving when out of limits."""

    @abstractmethod
    def set_yaw(self, yaw: float) -> DriverState:
        """Rotate the gripper about z to yaw rad."""

    @abstractmethod
    def open_gripper(self) -> DriverState:
        """Open the jaws fully (tool.max_width)."""

    @abstractmethod
    def close_gripper(self) -> DriverState:
        """Close the jaws until they stop (on an object or fully closed)."""

    @abstractmethod
    def state(self) -> DriverState:
        """Current state without moving."""


class SimulatedDeltaDriver(DeltaDriver):
    """Kinematic simulation: motions are instantaneous, joint limits are enforced exactly as a real
    controller would refuse them. `contact_width` (set by the cell's physics) is where closing stops."""

    def __init__(self, *, geometry: DeltaGeometry = DeltaGeometry(), tool: ToolConfig = ToolConfig(),
                 home_theta_deg=(30.0, 30.0, 30.0), clock: Callable[[], int] = time.time_ns):
        self.geometry = geometry
        self.tool = tool
        self._clock = clock
        self._theta = np.deg2rad(np.asarray(home_theta_deg, np.float64))
        check_joint_limits(self._theta, geometry=geometry)
        self._yaw = 0.0
        self._closed = False
        self._width = tool.max_width
        self.contact_width = 0.0  # width at which the jaws stop when closing (0 = nothing between them)

    def move_joints(self, theta):
        theta = np.asarray(theta, np.float64).reshape(3)
        check_joint_limits(theta, geometry=self.geometry)
        self._theta = theta.copy()
        return self.state()

    def set_yaw(self, yaw):
        lo, hi = np.deg2rad(self.tool.yaw_min_deg), np.deg2rad(self.tool.yaw_max_deg)
        if not lo - 1e-9 <= yaw <= hi + 1e-9:
            raise ValueError(f"yaw {np.rad2deg(yaw):.1f} deg outside [{self.tool.yaw_min_deg}, {self.tool.yaw_max_deg}] deg")
        self._yaw = float(yaw)
        return self.state()

    def open_gripper(self):
        self._closed, self._width = False, self.tool.max_width
        return self.state()

    def close_gripper(self):
        self._closed, self._width = True, float(max(0.0, min(self.contact_width, self.tool.max_width)))
        return self.state()

    def state(self):
        xyz, _ = forward_kinematics(self._theta, geometry=self.geometry)
        return DriverState(
            timestamp_ns=int(self._clock()),
            theta=self._theta.copy(),
            xyz=xyz[0],
            yaw=self._yaw,
            gripper_closed=self._closed,
            gripper_width=self._width,
            holding=self._closed and self._width > 1e-4,
        )


@dataclass(frozen=True, kw_only=True)
class ExecutionLog:
    """What happened during one plan execution: the commands sent and the states read back."""

    commands: list = field(default_factory=list)  # (waypoint name, theta (3,), yaw)
    states: list = field(default_factory=list)  # DriverState after each step
    holding_after_lift: bool = False


def execute_plan(driver: DeltaDriver, plan: GraspPlan, *, on_command=None, on_state=None, on_gripper=None,
                 before_close: Callable[[], None] | None = None) -> ExecutionLog:
    """Run a GraspPlan: yaw, open, above, descend, close, lift, place, open.

    Callbacks (for logging) receive (name, theta, yaw) for each joint command and the DriverState after
    each motion / gripper action. `before_close` lets a simulator decide where the jaws stop.
    """
    commands, states, holding_after_lift = [], [], False

    def command(name, theta, yaw):
        commands.append((name, np.asarray(theta).copy(), float(yaw)))
        if on_command:
            on_command(name, theta, yaw)

    def record(st, gripper=False):
        states.append(st)
        cb = on_gripper if gripper else on_state
        if cb:
            cb(st)
        return st

    record(driver.set_yaw(float(plan.yaw[0])))
    record(driver.open_gripper(), gripper=True)
    for i, name in enumerate(plan.names):
        if name == "close":
            if before_close:
                before_close()
            record(driver.close_gripper(), gripper=True)
            continue
        command(name, plan.theta[i], plan.yaw[i])
        st = record(driver.move_joints(plan.theta[i]))
        if name == "lift":
            holding_after_lift = bool(st.holding)
    record(driver.open_gripper(), gripper=True)
    return ExecutionLog(commands=commands, states=states, holding_after_lift=holding_after_lift)
