"""Delta parallel robot of the 4-DoF cell: kinematics, top-down grasp plans, driver interface."""

from gtg_data.robot.delta import (
    DeltaGeometry,
    IKResult,
    ReachabilityError,
    check_joint_limits,
    forward_kinematics,
    inverse_kinematics,
    solve_ik_checked,
    workspace_samples,
)
from gtg_data.robot.driver import DeltaDriver, DriverState, ExecutionLog, SimulatedDeltaDriver, execute_plan
from gtg_data.robot.plan import (
    GraspPlan,
    ToolConfig,
    effector_targets,
    executable_mask,
    grasp_yaw,
    plan_topdown_grasp,
    yaw_command,
)

__all__ = [
    "DeltaGeometry", "IKResult", "ReachabilityError", "check_joint_limits", "forward_kinematics",
    "inverse_kinematics", "solve_ik_checked", "workspace_samples", "DeltaDriver", "DriverState",
    "ExecutionLog", "SimulatedDeltaDriver", "execute_plan", "GraspPlan", "ToolConfig", "effector_targets",
    "executable_mask", "grasp_yaw", "plan_topdown_grasp", "yaw_command",
]
