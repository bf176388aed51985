"""Pre-send trajectory checks and the named-fault mapping of controller codes."""
from __future__ import annotations

import numpy as np
import pytest

from drivers.arm import ArmFault, describe_error_code, fault_for_error_code
from drivers.arm_checks import check_joint_target, prepare_stream, time_scaled
from drivers.joint_motion import braking, point_to_point
from robot_model.xarm6 import HOME_Q, XARM6_LIMITS
from drivers.arm import TargetRejected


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
