"""Motion planning: straight segment, planning around an obstacle, Ruckig time parameterization limits."""
from __future__ import annotations

import numpy as np
import pytest

from robot_model import xarm6
from robot_model.collision import CollisionModel
from robot_model.kinematics import RobotModel
from robot_model.motion import MotionOptions, MotionPlanner, PlanningError, time_parameterize
from robot_model.xarm6 import XARM6_LIMITS
from tests.robot_model.voxel_blocks import voxel_block


@pytest.fixture(scope="module")
def model():
    return RobotModel()


def _blocked_problem(model):
    """Home -> joint1 + 2 rad, with a 12 cm block where the camera passes half way."""
    q0 = xarm6.HOME_Q.copy()
    q1 = q0.copy()
    q1[0] += 2.0
    qm = q0.copy()
    qm[0] += 1.0
    cm = CollisionModel()
    cm.set_obstacles(voxel_block(model.fk_camera(qm)[:3, 3], 1), 0.04)
    return cm, q0, q1


def _assert_on_polyline(traj, W, tol=1e-6):
    """Every trajectory sample lies on one of the straight pieces of W."""
    for q in traj.q[:: max(1, traj.n_samples // 200)]:
        best = np.inf
        for a, b in zip(W[:-1], W[1:]):
            d = b - a
            s = np.clip((q - a) @ d / max(d @ d, 1e-18), 0, 1)
            best = min(best, np.linalg.norm(a + s * d - q))
        assert best < tol


def test_straight_segment_when_free(model):
    planner = MotionPlanner(model, CollisionModel())
    q1 = xarm6.HOME_Q + np.array([0.4, 0.1, -0.2, 0.3, 0.2, -0.5])
    traj = planner.plan(xarm6.HOME_Q, q1)
    assert planner.last_info.method == "straight"
    np.testing.assert_allclose(traj.q[0], xarm6.HOME_Q)
    np.testing.assert_allclose(traj.q[-1], q1)
    np.testing.assert_allclose(traj.qd[[0, -1]], 0.0, atol=1e-9)
    np.testing.assert_allclose(np.diff(traj.t_s)[:-1], 0.01, atol=1e-12)
    traj.check_limits(planner.time_limits)
    _assert_on_polyline(traj, np.vstack([xarm6.HOME_Q, q1]))


def test_plans_around_an_obstacle(model):
    cm, q0, q1 = _blocked_problem(model)
    assert not cm.segment_valid(q0, q1)
    planner = MotionPlanner(model, cm)
    traj = planner.plan(q0, q1)
    assert planner.last_info.method in ("via_point", "rrtconnect")
    assert planner.last_info.n_waypoints >= 3
    assert not cm.in_collision_batch(traj.q).any()
    W = planner.last_info.waypoints
    for a, b in zip(W[:-1], W[1:]):
        assert cm.segment_valid(a, b)
    _assert_on_polyline(traj, W)
    traj.check_limits(planner.time_limits)
    np.testing.assert_allclose(traj.q[-1], q1)


def test_rrtconnect_path_around_an_obstacle(model):
    cm, q0, q1 = _blocked_problem(model)
    planner = MotionPlanner(model, cm, MotionOptions(n_via_points=0, planning_time_s=2.0))
    traj = planner.plan(q0, q1)
    assert planner.last_info.method == "rrtconnect"
    assert not cm.in_collision_batch(traj.q).any()
    traj.check_limits(planner.time_limits)


def test_invalid_start_or_goal_is_refused(model):
    cm, q0, q1 = _blocked_problem(model)
    qm = q0.copy()
    qm[0] += 1.0
    planner = MotionPlanner(model, cm)
    with pytest.raises(PlanningError, match="goal is in collision"):
        planner.plan(q0, qm)
    strict = MotionPlanner(model, cm, MotionOptions(escape_start_collision=False))
    with pytest.raises(PlanningError, match=r"start is in collision \(map:"):
        strict.plan(qm, q0)
    folded = np.array([0.0, 2.0, 0.0, 0.0, 0.0, 0.0])  # self-collision: never escaped
    with pytest.raises(PlanningError, match="start is in collision.*self:"):
        planner.plan(folded, q0)
    bad = q0.copy()
    bad[2] = 1.0
    with pytest.raises(ValueError, match="goal: joint3"):
        planner.plan(q0, bad)


def test_start_touching_map_voxels_backs_out(model):
    cm, q0, q1 = _blocked_problem(model)
    qm = q0.copy()
    qm[0] += 1.0  # the camera sits inside the block
    n_before = cm.n_obstacles
    planner = MotionPlanner(model, cm)
    traj = planner.plan(qm, q0)
    assert planner.last_info.n_escaped_cells > 0
    np.testing.assert_allclose(traj.q[-1], q0)
    # the obstacles are back afterwards, and the escape only ignored cells touching the start
    assert cm.n_obstacles == n_before and cm.in_collision(qm)
    touched = cm.map_cells_touching(qm)
    assert 0 < len(touched) <= n_before
    with cm.ignoring_cells(touched):
        assert not cm.in_collision(qm)
    assert cm.in_collision(qm)


def test_time_parameterization_respects_scaled_limits_through_waypoints():
    W = np.array([xarm6.HOME_Q, xarm6.HOME_Q + [1.0, 0.3, -0.4, 1.5, 0.5, -2.0], xarm6.HOME_Q + [-0.5, 0, 0, 0, 0, 0]])
    lim = XARM6_LIMITS.scaled(0.5, 0.5, 0.5)
    traj = time_parameterize(W, lim, dt_s=0.004)
    traj.check_limits(lim)
    # the velocity limit is actually used (the long joint-6 move cruises at it)
    assert np.abs(traj.qd).max() > 0.95 * lim.velocity.max()
    # it stops at the middle waypoint
    k = int(np.argmin(np.linalg.norm(traj.q - W[1], axis=1)))
    assert np.linalg.norm(traj.q[k] - W[1]) < 1e-3
    assert np.abs(traj.qd[k]).max() < 0.05
    _assert_on_polyline(traj, W)
    with pytest.raises(ValueError, match="waypoint 0"):
        time_parameterize(np.array([xarm6.JOINT_UPPER + 1, xarm6.HOME_Q]), lim)
    assert time_parameterize(W[:1], lim).duration_s == 0.0


def test_velocity_scale_slows_the_motion(model):
    q1 = xarm6.HOME_Q + np.array([1.5, 0, 0, 0, 0, 0])
    fast = MotionPlanner(model, CollisionModel(), MotionOptions(velocity_scale=1.0)).plan(xarm6.HOME_Q, q1)
    slow = MotionPlanner(model, CollisionModel(), MotionOptions(velocity_scale=0.2)).plan(xarm6.HOME_Q, q1)
    assert slow.duration_s > fast.duration_s
    assert np.abs(slow.qd).max() <= 0.2 * 3.14 * (1 + 1e-6)


def test_plan_to_camera_pose(model):
    cm = CollisionModel()
    planner = MotionPlanner(model, cm)
    T = model.fk_camera(xarm6.HOME_Q + np.array([0.3, 0.2, -0.2, 0.0, 0.3, 0.0]))
    traj, q_goal = planner.plan_to_camera(xarm6.HOME_Q, T[:3, 3], T[:3, 2])
    Tg = model.fk_camera(traj.q[-1])
    assert np.linalg.norm(Tg[:3, 3] - T[:3, 3]) < 2e-3
    assert Tg[:3, 2] @ T[:3, 2] > np.cos(np.radians(1))
    np.testing.assert_allclose(traj.q[-1], q_goal)
    with pytest.raises(PlanningError, match="IK"):
        planner.plan_to_camera(xarm6.HOME_Q, [0.0, -2.5, 1.0], [0.0, -1.0, 0.0])


def test_options_validation():
    with pytest.raises(ValueError, match="velocity_scale"):
        MotionOptions(velocity_scale=0)
    with pytest.raises(ValueError, match="dt_s"):
        MotionOptions(dt_s=0.5)
