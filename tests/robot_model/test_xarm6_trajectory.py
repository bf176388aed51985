"""xArm6 constants, joint limits and TimedTrajectory."""
from __future__ import annotations

import math

import numpy as np
import pytest

from robot_model import xarm6
from robot_model.trajectory import TimedTrajectory, TrajectoryLimitError
from robot_model.xarm6 import XARM6_LIMITS, JointLimitError, JointLimits


def test_constants_match_ufactory_tables():
    assert xarm6.JOINT_NAMES == ("joint1", "joint2", "joint3", "joint4", "joint5", "joint6")
    # exact pi/2 (the yaml's 1.5708 is what made the URDF differ from the DH table)
    assert xarm6.JOINT_ORIGINS[1][1][0] == -math.pi / 2
    assert xarm6.JOINT_ORIGINS[4][1][0] == math.pi / 2
    np.testing.assert_allclose(np.rad2deg(xarm6.HOME_Q), [0, -45, -45, 0, 0, 90])
    np.testing.assert_allclose(xarm6.MDH_TABLE[2][1], 0.2894866, atol=1e-7)  # sqrt(284.5^2 + 53.5^2) mm
    np.testing.assert_allclose(xarm6.MDH_TABLE[1][3], -1.3849179, atol=1e-7)
    assert XARM6_LIMITS.within(xarm6.HOME_Q)
    assert np.all(xarm6.IK_HINTS_Q.shape == (8, 6))


def test_mdh_zero_pose_is_known_flange_pose():
    T = xarm6.mdh_fk(np.zeros(6))
    np.testing.assert_allclose(T[:3, 3], [0.207, 0.0, 0.112], atol=1e-12)
    np.testing.assert_allclose(T[:3, :3], np.diag([1.0, -1.0, -1.0]), atol=1e-12)


def test_joint_limits_validation_and_errors():
    with pytest.raises(ValueError, match="lower"):
        JointLimits(lower=np.zeros(6), upper=np.zeros(6))
    with pytest.raises(ValueError, match="velocity"):
        JointLimits(velocity=np.zeros(6))
    with pytest.raises(ValueError, match="velocity_scale"):
        XARM6_LIMITS.scaled(velocity_scale=1.5)
    q = xarm6.HOME_Q.copy()
    q[2] = 0.5  # joint3 upper limit is 0.174532 (the narrowest known table)
    with pytest.raises(JointLimitError, match="joint3"):
        XARM6_LIMITS.check_position(q)
    assert XARM6_LIMITS.clip(q)[2] == pytest.approx(0.174532)
    s = XARM6_LIMITS.scaled(0.5, 0.25, 1.0)
    np.testing.assert_allclose(s.velocity, XARM6_LIMITS.velocity * 0.5)
    np.testing.assert_allclose(s.acceleration, XARM6_LIMITS.acceleration * 0.25)


def _cubic_trajectory(n=21, T=2.0):
    # q(t) = a t^3 per joint: cubic Hermite interpolation of a cubic is exact
    t = np.linspace(0.0, T, n)
    a = np.linspace(0.01, 0.06, 6)
    q = xarm6.HOME_Q + np.outer(t**3, a)
    qd = np.outer(3 * t**2, a)
    qdd = np.outer(6 * t, a)
    return TimedTrajectory(t, q, qd, qdd), a


def test_sample_exact_at_knots_and_interpolates_cubic():
    traj, a = _cubic_trajectory()
    assert traj.duration_s == pytest.approx(2.0)
    q, qd, qdd = traj.sample(traj.t_s[7])
    np.testing.assert_allclose(q, traj.q[7])
    np.testing.assert_allclose(qd, traj.qd[7])
    t = np.array([0.033, 0.77, 1.51])
    q, qd, qdd = traj.sample(t)
    np.testing.assert_allclose(q, xarm6.HOME_Q + np.outer(t**3, a), atol=1e-12)
    assert q.shape == (3, 6)
    # clamped outside [0, duration]
    np.testing.assert_allclose(traj.sample(5.0)[0], traj.q[-1])
    np.testing.assert_allclose(traj.sample(-1.0)[0], traj.q[0])


def test_resampled_ends_on_duration():
    traj, a = _cubic_trajectory()
    r = traj.resampled(0.3)
    assert r.t_s[-1] == pytest.approx(2.0)
    np.testing.assert_allclose(r.q[-1], traj.q[-1])
    assert np.all(np.diff(r.t_s) > 0)


def test_trajectory_validation():
    with pytest.raises(ValueError, match="t_s"):
        TimedTrajectory(np.array([0.0, 0.0]), np.zeros((2, 6)), np.zeros((2, 6)), np.zeros((2, 6)))
    with pytest.raises(ValueError, match="q"):
        TimedTrajectory(np.array([0.0, 1.0]), np.zeros((3, 6)), np.zeros((2, 6)), np.zeros((2, 6)))
    with pytest.raises(ValueError, match="start at 0"):
        TimedTrajectory(np.array([1.0, 2.0]), np.zeros((2, 6)), np.zeros((2, 6)), np.zeros((2, 6)))
    s = TimedTrajectory.stationary(xarm6.HOME_Q)
    assert s.duration_s == 0.0
    np.testing.assert_allclose(s.sample(0.4)[0], xarm6.HOME_Q)


def test_check_limits_names_the_violation():
    traj, _ = _cubic_trajectory()
    traj.check_limits(XARM6_LIMITS)  # within all limits: returns None
    fast = TimedTrajectory(traj.t_s, traj.q, traj.qd * 100.0, traj.qdd)
    with pytest.raises(TrajectoryLimitError, match=r"velocity: \|joint5\| = 3.7500 rad/s at t = 0.5000 s"):
        fast.check_limits(XARM6_LIMITS)
    q = traj.q.copy()
    q[5, 2] = 1.0
    with pytest.raises(TrajectoryLimitError, match="position: joint3"):
        TimedTrajectory(traj.t_s, q, traj.qd, traj.qdd).check_limits(XARM6_LIMITS)
    jerky = traj.qdd.copy()
    jerky[10, 0] = 5.0  # a 5 rad/s^2 step over 0.1 s = 50 rad/s^3 > 20
    with pytest.raises(TrajectoryLimitError, match="jerk"):
        TimedTrajectory(traj.t_s, traj.q, traj.qd, jerky).check_limits(XARM6_LIMITS)
