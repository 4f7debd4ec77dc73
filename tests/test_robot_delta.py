"""Delta kinematics against robot.md §4's checked example, IK/FK round trips, limits and grasp plans."""

from __future__ import annotations

import numpy as np
import pytest

from gtg_data.grasp import GraspArray
from gtg_data.robot import (
    DeltaGeometry,
    ReachabilityError,
    SimulatedDeltaDriver,
    ToolConfig,
    executable_mask,
    execute_plan,
    forward_kinematics,
    inverse_kinematics,
    plan_topdown_grasp,
    solve_ik_checked,
    workspace_samples,
)
from gtg_data.robot.delta import elbow_sphere_centres


def test_ik_worked_example():
    th = np.rad2deg(inverse_kinematics([[0, 0, -0.25], [0.05, 0.02, -0.28]]).theta)
    np.testing.assert_allclose(th[0], [52.534] * 3, atol=5e-4)
    np.testing.assert_allclose(th[1], [75.057, 47.380, 79.625], atol=5e-4)


def test_sphere_centres_worked_example():
    th = inverse_kinematics([[0.05, 0.02, -0.28]]).theta
    c = elbow_sphere_centres(th)[0]
    np.testing.assert_allclose(c, [[0, -0.12769, -0.10821], [0.15125, 0.08733, -0.08242],
                                   [-0.10304, 0.05949, -0.11017]], atol=1e-5)


def test_fk_worked_example():
    p, ok = forward_kinematics(np.deg2rad([[0, 0, 0], [30, 60, 45]]))
    assert ok.all()
    np.testing.assert_allclose(p, [[0, 0, -0.09686], [-0.02324, -0.03695, -0.22348]], atol=1e-5)


def test_round_trip_over_workspace():
    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(-0.15, 0.15, 4000), rng.uniform(-0.15, 0.15, 4000), rng.uniform(-0.33, -0.07, 4000)])
    res = inverse_kinematics(pts)
    good = res.reachable.all(axis=1)
    assert good.sum() > 1000
    back, ok = forward_kinematics(res.theta[good])
    assert ok.all()
    assert np.abs(back - pts[good]).max() < 1e-9
    # and FK -> IK from random joint vectors
    th = np.deg2rad(rng.uniform(-20, 80, (500, 3)))
    p, ok = forward_kinematics(th)
    res2 = inverse_kinematics(p[ok])
    np.testing.assert_allclose(res2.theta, th[ok], atol=1e-8)


def test_workspace_matches_spec_centre_column():
    z = np.arange(-0.5, 0.0, 0.001)
    line = np.column_stack([np.zeros_like(z), np.zeros_like(z), z])
    col = line[inverse_kinematics(line).ok]
    w = workspace_samples(step=0.01)
    assert len(w) > 1000 and inverse_kinematics(w).ok.all()
    # robot.md §4: with theta in [-40, 90] deg the centre column spans z in [-0.321, -0.069]
    assert col[:, 2].min() == pytest.approx(-0.321, abs=0.006)
    assert col[:, 2].max() == pytest.approx(-0.069, abs=0.006)


def test_out_of_workspace_names_arm():
    with pytest.raises(ReachabilityError, match=r"arm \d"):
        solve_ik_checked([[0.0, 0.0, -0.6]])
    with pytest.raises(ReachabilityError, match="theta"):
        # reachable by the loop equations but beyond the 90 deg limit of some arm
        g = DeltaGeometry(theta_max_deg=50.0)
        solve_ik_checked([[0.05, 0.02, -0.28]], geometry=g)


def _topdown(xyz, yaw, depth=0.02, width=0.10):
    xyz = np.atleast_2d(xyz)
    yaw = np.atleast_1d(yaw)
    x = np.tile([0.0, 0.0, -1.0], (len(yaw), 1))
    y = np.stack([np.cos(yaw), np.sin(yaw), np.zeros_like(yaw)], 1)
    z = np.cross(x, y)
    R = np.stack([x, y, z], axis=2)
    return GraspArray.from_components(R, xyz, width, depths=depth)


def test_plan_and_execute_topdown():
    geom = DeltaGeometry().scaled(2.0)
    tool = ToolConfig()
    g = _topdown([0.05, -0.03, -0.55], np.deg2rad(120.0))
    plan = plan_topdown_grasp(g, geometry=geom, tool=tool)
    # effector target = t + (L_tip - d) z
    np.testing.assert_allclose(plan.xyz[1], [0.05, -0.03, -0.55 + tool.tip_length - 0.02], atol=1e-7)
    # yaw folded into [-90, 90): 120 deg -> -60 deg
    assert np.rad2deg(plan.yaw[0]) == pytest.approx(-60.0)
    p, _ = forward_kinematics(plan.theta, geometry=geom)
    np.testing.assert_allclose(p, plan.xyz, atol=1e-9)
    drv = SimulatedDeltaDriver(geometry=geom, tool=tool)
    drv.contact_width = 0.04
    log = execute_plan(drv, plan)
    assert log.holding_after_lift
    assert [c[0] for c in log.commands] == ["above", "descend", "lift", "place"]
    assert not drv.state().gripper_closed


def test_executable_mask_vectorised_and_refusal():
    geom = DeltaGeometry().scaled(2.0)
    g = _topdown([[0.0, 0.0, -0.55], [0.6, 0.0, -0.55], [0.0, 0.0, -0.55]], np.zeros(3))
    g.array[2, 4:13] = np.eye(3).ravel()  # approach along +x: not top-down
    np.testing.assert_array_equal(executable_mask(g, geometry=geom), [True, False, False])
    with pytest.raises(ReachabilityError, match="waypoint 'above'|waypoint 'descend'"):
        plan_topdown_grasp(g[1], geometry=geom)
    with pytest.raises(ReachabilityError, match="not top-down"):
        plan_topdown_grasp(g[2], geometry=geom)
    drv = SimulatedDeltaDriver(geometry=geom)
    with pytest.raises(ReachabilityError, match="theta1"):
        drv.move_joints(np.deg2rad([120.0, 0.0, 0.0]))
