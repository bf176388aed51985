"""Pre-send trajectory checks and the named-fault mapping of controller codes."""
from __future__ import annotations

import numpy as np
import pytest

from drivers.arm import ArmFault, describe_error_code, fault_for_error_code
from drivers.arm_checks import check_joint_target, prepare_stream, time_scaled
from drivers.joint_motion import braking, point_to_point
from robot_model.xarm6 import HOME_Q, XARM6_LIMITS
from drivers.arm import TargetRejected
from robot_model.trajectory import TimedTrajectory


def test_controller_codes_map_to_named_faults():
    assert fault_for_error_code(24) == ArmFault.SPEED_LIMIT
    assert fault_for_error_code(31) == ArmFault.COLLISION
    assert fault_for_error_code(23) == ArmFault.JOINT_LIMIT
    assert fault_for_error_code(22) == ArmFault.SELF_COLLISION
    assert fault_for_error_code(35) == ArmFault.SAFETY_BOUNDARY
    assert fault_for_error_code(2) == ArmFault.EMERGENCY_STOP and not ArmFault.EMERGENCY_STOP.recoverable
    assert fault_for_error_code(14) == ArmFault.SERVO_ERROR
    assert fault_for_error_code(99) == ArmFault.CONTROLLER_ERROR
    assert describe_error_code(24) == "C24 Speed exceeds limit"
    assert ArmFault.HOLD_REQUESTED.is_request and not ArmFault.COLLISION.is_request


def test_time_scaling_keeps_the_path_and_scales_the_derivatives():
    traj = point_to_point(HOME_Q, HOME_Q + 0.3, XARM6_LIMITS, dt_s=0.01)
    slow = time_scaled(traj, 0.5)
    assert slow.duration_s == pytest.approx(2 * traj.duration_s)
    assert np.allclose(slow.q, traj.q)
    assert np.allclose(slow.qd, traj.qd * 0.5) and np.allclose(slow.qdd, traj.qdd * 0.25)
    with pytest.raises(TargetRejected, match="speed_scale"):
        time_scaled(traj, 0.0)


def test_prepare_stream_resamples_at_the_stream_period():
    traj = point_to_point(HOME_Q, HOME_Q + 0.3, XARM6_LIMITS, dt_s=0.01)
    s = prepare_stream(traj, XARM6_LIMITS, 0.004, 1.0, HOME_Q, 0.01)
    assert np.allclose(np.diff(s.t_s)[:-1], 0.004) and s.duration_s == pytest.approx(traj.duration_s)
    assert np.allclose(s.q[-1], traj.q_end)


def test_joint_target_outside_limits_names_the_joint():
    with pytest.raises(TargetRejected, match="joint5"):
        check_joint_target(np.array([0, 0, 0, 0, 3.5, 0]), XARM6_LIMITS)


def test_braking_reaches_rest_within_limits():
    stop = braking(HOME_Q, np.full(6, 1.0), np.zeros(6), XARM6_LIMITS, dt_s=0.004)
    assert np.allclose(stop.qd[-1], 0, atol=1e-9)
    stop.check_limits(XARM6_LIMITS, rel_tol=0.02)
    assert np.all(stop.q[-1] > HOME_Q)  # kept moving forward while decelerating


def test_workspace_box_check_from_the_robot_model():
    from robot_model.config import RobotConfig
    from robot_model.kinematics import RobotModel
    from drivers.arm_checks import workspace_box_check

    model = RobotModel(RobotConfig())
    check = workspace_box_check(model)
    assert check(HOME_Q)
    z_cam = model.fk_camera(HOME_Q)[2, 3]
    tight = workspace_box_check(RobotModel(RobotConfig(workspace_min_m=(-1.2, -2.0, z_cam + 0.05))))
    with pytest.raises(ValueError, match="outside the workspace box"):
        tight(HOME_Q)
    traj = point_to_point(HOME_Q, HOME_Q + 0.1, XARM6_LIMITS, dt_s=0.01)
    with pytest.raises(TargetRejected, match="workspace"):
        prepare_stream(traj, XARM6_LIMITS, 0.01, 1.0, HOME_Q, 0.01, workspace_check=tight)


def overshooting_trajectory(q0: np.ndarray, joint: int = 2, margin_rad: float = 0.05) -> TimedTrajectory:
    """Two knots at q0 whose velocities point out and back (+v, -v): every stored sample is within the limits
    (position, velocity, acceleration, jerk), but the cubic Hermite between them bulges h v / 4 past the upper
    limit of ``joint`` (by ``margin_rad``). Only a check of the *streamed* (resampled) samples can refuse it."""
    q0 = np.asarray(q0, dtype=float)
    bulge = XARM6_LIMITS.upper[joint] - q0[joint] + margin_rad
    h = 1.0
    v = 4.0 * bulge / h
    while v > 0.9 * XARM6_LIMITS.velocity[joint]:
        h *= 1.25
        v = 4.0 * bulge / h
    qd = np.zeros((2, 6))
    qd[:, joint] = (v, -v)
    qdd = np.zeros((2, 6))
    qdd[:, joint] = -2.0 * v / h  # the bulge's own (constant) acceleration: no jerk
    return TimedTrajectory(np.array([0.0, h]), np.stack([q0, q0]), qd, qdd)


def test_streamed_samples_are_checked_against_the_joint_limits_themselves():
    """The resampled stream is checked on its own, not only the trajectory's stored samples: a bulge between
    two in-limit knots is refused, naming the streamed sample, the joint and the limit."""
    traj = overshooting_trajectory(HOME_Q)
    traj.check_limits(XARM6_LIMITS)  # the earlier check passes it: the next refusal can only be the stream's own
    assert traj.resampled(0.004).q[:, 2].max() > XARM6_LIMITS.upper[2]
    first = int(np.argmax(traj.resampled(0.004).q[:, 2] > XARM6_LIMITS.upper[2]))
    with pytest.raises(TargetRejected, match=rf"streamed sample {first} \(t = .* joint3 = .* outside"):
        prepare_stream(traj, XARM6_LIMITS, 0.004, 1.0, HOME_Q, 0.01)  # names the first sample outside
    below = overshooting_trajectory(HOME_Q, margin_rad=-0.05)  # the same kind of bulge, 0.05 rad short of it
    assert prepare_stream(below, XARM6_LIMITS, 0.004, 1.0, HOME_Q, 0.01).q[:, 2].max() < XARM6_LIMITS.upper[2]


def _straight(rate_factor: float, n: int = 50, dt: float = 0.004) -> TimedTrajectory:
    """joint1 moving at rate_factor x its velocity limit while its qd claims exactly the limit (a trajectory
    whose q and qd disagree by rate_factor - 1)."""
    v = XARM6_LIMITS.velocity[0]
    t = np.arange(n) * dt
    q = np.tile(HOME_Q, (n, 1))
    q[:, 0] += rate_factor * v * t
    qd = np.zeros((n, 6))
    qd[:, 0] = v
    return TimedTrajectory(t, q, qd, np.zeros((n, 6)))


@pytest.mark.parametrize("rate_factor, refused", [(1.005, False), (1.02, True)])
def test_step_check_tolerates_one_percent_between_q_and_qd(rate_factor, refused):
    """Streamed steps may exceed velocity x period by the documented 1 % (q and qd from one planner agree to
    round-off), not by 2 %; the refusal names the step, its time and the resulting speed."""
    traj = _straight(rate_factor)
    if not refused:
        assert prepare_stream(traj, XARM6_LIMITS, 0.004, 1.0, HOME_Q, 0.01).n_samples == traj.n_samples
        return
    v = rate_factor * XARM6_LIMITS.velocity[0]
    with pytest.raises(TargetRejected, match=rf"step 0->1 \(t = 0.0000 s\) moves joint1 .* = {v:.3f} rad/s, over"):
        prepare_stream(traj, XARM6_LIMITS, 0.004, 1.0, HOME_Q, 0.01)


def test_a_step_after_a_legal_one_is_named_with_its_own_speed():
    traj = _straight(1.02)
    traj.q[1:, 0] -= 0.02 * XARM6_LIMITS.velocity[0] * 0.004  # step 0->1 at the limit, the rest 2 % over it
    v = 1.02 * XARM6_LIMITS.velocity[0]
    with pytest.raises(TargetRejected, match=rf"step 1->2 \(t = 0.0040 s\) moves joint1 .* = {v:.3f} rad/s, over"):
        prepare_stream(traj, XARM6_LIMITS, 0.004, 1.0, HOME_Q, 0.01)


@pytest.mark.parametrize("offset, refused", [(0.009, False), (0.05, True)])
def test_start_tolerance_on_both_sides(offset, refused):
    """A trajectory must start within start_tolerance_rad of the arm's joints (0.01 rad here)."""
    traj = point_to_point(HOME_Q, HOME_Q + 0.2, XARM6_LIMITS, dt_s=0.01)
    arm = HOME_Q + np.array([offset, 0, 0, 0, 0, 0])
    if not refused:
        prepare_stream(traj, XARM6_LIMITS, 0.004, 1.0, arm, 0.01)
        return
    with pytest.raises(TargetRejected, match=rf"starts 0.0500 rad away from the arm on joint1 \(start "
                                             rf"{HOME_Q[0]:.5f}, arm {arm[0]:.5f}; tolerance 0.01 rad\)"):
        prepare_stream(traj, XARM6_LIMITS, 0.004, 1.0, arm, 0.01)


def test_a_two_sample_jump_is_refused():
    """The shortest stream (two samples one period apart) still has its step checked: qd says 0, q jumps."""
    q = np.stack([HOME_Q, HOME_Q + np.array([0.1, 0, 0, 0, 0, 0])])
    traj = TimedTrajectory(np.array([0.0, 0.004]), q, np.zeros((2, 6)), np.zeros((2, 6)))
    traj.check_limits(XARM6_LIMITS)  # its stored velocities and accelerations are all within the limits
    with pytest.raises(TargetRejected, match=r"step 0->1 .* joint1 by 0.10000 rad"):
        prepare_stream(traj, XARM6_LIMITS, 0.004, 1.0, HOME_Q, 0.01)
