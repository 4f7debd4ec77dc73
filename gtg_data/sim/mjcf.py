"""The MJCF (MuJoCo XML) of a world: table slab, free objects from convex parts, and the hand.

Hand (frame = GraspNet gripper frame: x approach, y closing, z height): a wrist body on three world-axis
slide joints (position actuators; gravity compensated), the hand body below it whose orientation is set
per trial, a palm box and two finger boxes on slide joints along the closing axis, each driven by a
force-limited position controller. Box sizes are set per trial from the grasp's width and depth
(gtg_data.sim.world.SimWorld.set_hand); the values written here are placeholders overwritten before use.
"""

from __future__ import annotations

import numpy as np

from gtg_data.geometry import matrix_to_quat_wxyz
from gtg_data.sim.bodies import BodySpec
from gtg_data.sim.config import HandConfig, WorldConfig

HAND_GEOMS = ("palm", "finger_l", "finger_r", "stem")


def _f(values) -> str:
    return " ".join(f"{float(x):.9g}" for x in np.asarray(values).ravel())


def _pose_attrs(T: np.ndarray) -> str:
    return f'pos="{_f(T[:3, 3])}" quat="{_f(matrix_to_quat_wxyz(T[:3, :3]))}"'


def finger_travel(hand: HandConfig) -> float:
    """Largest inward travel of one finger: half the largest opening plus the force overshoot."""
    return hand.max_opening / 2 + overshoot(hand)


def overshoot(hand: HandConfig) -> float:
    """How far past the centre the finger targets go, so the force limit (not the gain) sets the grip."""
    return 1.5 * hand.grip_force / hand.finger_kp


def world_xml(bodies: list[BodySpec], table_pose: np.ndarray | None, *, hand: HandConfig, world: WorldConfig) -> str:
    """MJCF text of the world (gravity -z of the world frame; the table top is the table frame's z = 0)."""
    cone = world.cone
    lines = [
        '<mujoco model="gtg-sim">',
        '  <compiler angle="radian" inertiafromgeom="false" boundmass="1e-6" boundinertia="1e-10"/>',
        f'  <option timestep="{world.timestep:.9g}" integrator="{world.integrator}" cone="{cone}" impratio="{world.impratio:.9g}" '
        f'iterations="{int(world.iterations)}" sleep_tolerance="{world.sleep_tolerance:.9g}" gravity="0 0 -9.81">',
        f'    <flag multiccd="{"enable" if world.multiccd else "disable"}" sleep="{"enable" if world.sleep else "disable"}"/>',
        "  </option>",
        "  <default>",
        f'    <geom condim="3" friction="1 {world.torsional_friction:.9g} {world.rolling_friction:.9g}" '
        f'solref="{_f(world.solref)}" solimp="{_f(world.solimp)}"/>',
        "  </default>",
        "  <asset>",
    ]
    for b in bodies:
        for k, (v, f) in enumerate(zip(b.parts.vertices, b.parts.faces)):
            lines.append(f'    <mesh name="m{b.object_id}_{k}" vertex="{_f(v)}" face="{_f(np.asarray(f, np.int64))}"/>')
    lines += ["  </asset>", "  <worldbody>"]
    if table_pose is not None:
        T = np.asarray(table_pose, np.float64).copy()
        T[:3, 3] = T[:3, 3] - T[:3, 2] * world.table_thickness / 2  # slab centre below the top
        hs = world.table_half_size
        lines.append(f'    <geom name="table" type="box" size="{hs:.9g} {hs:.9g} {world.table_thickness / 2:.9g}" '
                     f'{_pose_attrs(T)}/>')
    for b in bodies:
        J = b.inertia
        full = _f([J[0, 0], J[1, 1], J[2, 2], J[0, 1], J[0, 2], J[1, 2]])
        lines.append(f'    <body name="obj{b.object_id}" {_pose_attrs(b.pose)}>')
        lines.append(f'      <freejoint name="obj{b.object_id}"/>')
        lines.append(f'      <inertial pos="{_f(b.com)}" mass="{b.mass:.9g}" fullinertia="{full}"/>')
        for k in range(len(b.parts)):
            lines.append(f'      <geom name="g{b.object_id}_{k}" type="mesh" mesh="m{b.object_id}_{k}"/>')
        lines.append("    </body>")
    h = hand
    travel = finger_travel(h)
    hz = h.height / 2
    fm = h.finger_mass
    lines += [
        '    <body name="wrist" gravcomp="1" sleep="never">',
        '      <joint name="wrist_x" type="slide" axis="1 0 0" damping="0"/>',
        '      <joint name="wrist_y" type="slide" axis="0 1 0" damping="0"/>',
        '      <joint name="wrist_z" type="slide" axis="0 0 1" damping="0"/>',
        f'      <inertial pos="0 0 0" mass="{h.hand_mass:.9g}" diaginertia="1e-3 1e-3 1e-3"/>',
        '      <body name="hand" gravcomp="1">',
        f'        <inertial pos="0 0 0" mass="{h.hand_mass / 10:.9g}" diaginertia="1e-4 1e-4 1e-4"/>',
        f'        <geom name="palm" type="box" size="{h.palm_thickness / 2:.9g} 0.06 {hz:.9g}" '
        f'pos="{-h.depth_base - h.palm_thickness / 2:.9g} 0 0"/>',
    ]
    if h.stem_length > 0:
        x = -h.depth_base - h.palm_thickness - h.stem_length / 2
        lines.append(f'        <geom name="stem" type="box" size="{h.stem_length / 2:.9g} {h.finger_width:.9g} '
                     f'{hz:.9g}" pos="{x:.9g} 0 0"/>')
    for side, axis in (("l", "0 1 0"), ("r", "0 -1 0")):
        lines += [
            f'        <body name="finger_{side}_body" gravcomp="1">',
            f'          <joint name="finger_{side}" type="slide" axis="{axis}" range="0 {travel:.9g}" limited="true"/>',
            f'          <inertial pos="0 0 0" mass="{fm:.9g}" diaginertia="1e-5 1e-5 1e-5"/>',
            f'          <geom name="finger_{side}" type="box" size="0.02 {h.finger_width / 2:.9g} {hz:.9g}" '
            f'condim="4"/>',
            "        </body>",
        ]
    lines += ["      </body>", "    </body>", "  </worldbody>",
              '  <contact><exclude body1="finger_l_body" body2="finger_r_body"/></contact>']
    if h.coupled:  # finger_l = finger_r: the jaws stay symmetric about the hand's centre, like a linkage
        lines += ["  <equality>",
                  f'    <joint name="finger_coupling" joint1="finger_l" joint2="finger_r" polycoef="0 1 0 0 0" '
                  f'solref="{_f(h.coupling_solref)}"/>',
                  "  </equality>"]
    lines.append("  <actuator>")
    for ax in "xyz":
        lines.append(f'    <position name="wrist_{ax}" joint="wrist_{ax}" kp="{h.wrist_kp:.9g}" kv="{h.wrist_kv:.9g}"/>')
    for side in "lr":
        lines.append(f'    <position name="finger_{side}" joint="finger_{side}" kp="{h.finger_kp:.9g}" '
                     f'kv="{h.finger_kv:.9g}" forcelimited="true" forcerange="{-h.grip_force:.9g} {h.grip_force:.9g}" '
                     f'ctrllimited="true" ctrlrange="0 {travel:.9g}"/>')
    lines += ["  </actuator>", "</mujoco>"]
    return "\n".join(lines)
