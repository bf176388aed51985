"""SimulatedArm: the pure in-process arm follows the same Arm contract as the real driver."""
from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from drivers.arm import Arm, ArmFault, ArmFaultError, TargetRejected
from drivers.joint_motion import point_to_point
from mocks.sim_arm import SimArmConfig, SimulatedArm
from robot_model.trajectory import TimedTrajectory
from robot_model.xarm6 import HOME_Q, XARM6_LIMITS

DELTA = np.array([0.3, 0.2, -0.2, 0.1, 0.1, -0.3])


@pytest.fixture
def arm():
    with SimulatedArm(SimArmConfig(time_scale=0.0)) as a:
        yield a


def _move(arm, delta=DELTA):
    q0 = arm.read_state().q
    return point_to_point(q0, q0 + delta, XARM6_LIMITS, dt_s=0.01)


def test_is_an_arm_says_simulated_and_starts_at_home(arm):
    assert isinstance(arm, Arm)
    assert "simulated" in repr(arm)
    st = arm.read_state()
    assert np.allclose(st.q, HOME_Q) and st.state == 2 and st.mode == 1


def test_executes_instantly_and_ends_at_the_goal(arm):
    traj = _move(arm)
    res = arm.execute(traj)
    assert res.ok and np.allclose(arm.read_state().q, traj.q_end)
    assert res.samples_sent == traj.resampled(0.01).n_samples
    sent = np.array([q for _, q in arm.sent_log])
    assert np.all(np.abs(np.diff(sent, axis=0)) <= XARM6_LIMITS.velocity * 0.01 * 1.01 + 1e-9)


def test_same_refusals_as_the_real_driver(arm):
    q0 = arm.read_state().q
    with pytest.raises(TargetRejected, match="outside"):
        arm.execute(point_to_point(q0, q0 + np.array([0, 0, 1.2, 0, 0, 0]), XARM6_LIMITS))
    with pytest.raises(TargetRejected, match="starts"):
        arm.execute(TimedTrajectory.stationary(q0 + 0.1))
    with pytest.raises(TargetRejected, match="speed_scale"):
        arm.execute(_move(arm), speed_scale=1.5)
    arm2 = SimulatedArm(SimArmConfig(time_scale=0.0), workspace_check=lambda q: q[0] < 0.1)
    arm2.connect()
    with pytest.raises(TargetRejected, match="workspace"):
        arm2.execute(_move(arm2))
    assert arm.sent_log == [] and arm2.sent_log == []


@pytest.mark.parametrize("fault, code", [(ArmFault.COLLISION, 31), (ArmFault.SPEED_LIMIT, 24),
                                         (ArmFault.STREAM_STALLED, 0)])
def test_injected_fault_latches_holds_and_clears(arm, fault, code):
    seen = []
    arm.add_fault_listener(seen.append)
    arm.inject_fault(fault, after_samples=5)
    res = arm.execute(_move(arm))
    assert not res.ok and res.fault == fault and res.error_code == code and res.samples_sent == 5
    st = arm.read_state()
    assert st.state == 4 and st.fault == fault and np.all(st.dq == 0)
    assert [e.fault for e in seen] == [fault]
    with pytest.raises(ArmFaultError):
        arm.execute(_move(arm))
    arm.clear_faults()
    assert arm.execute(_move(arm, -DELTA * 0.5)).ok


def test_emergency_stop_is_not_software_clearable(arm):
    arm.inject_fault(ArmFault.EMERGENCY_STOP, after_samples=1)
    arm.execute(_move(arm))
    with pytest.raises(ArmFaultError, match="cannot be cleared"):
        arm.clear_faults()


def _after_samples(arm, action, n: int = 10) -> None:
    """Call action() on a thread once the arm has sent n more samples: mid-motion however loaded the machine
    is (a fixed timer may fire before the motion starts)."""
    n0 = len(arm.sent_log)

    def run() -> None:
        deadline = time.monotonic() + 30.0
        while len(arm.sent_log) < n0 + n and time.monotonic() < deadline:
            time.sleep(0.002)
        action()

    threading.Thread(target=run, daemon=True).start()


def test_stop_and_hold_during_a_real_time_motion():
    with SimulatedArm(SimArmConfig(time_scale=1.0)) as arm:
        traj = _move(arm, DELTA * 3)
        _after_samples(arm, arm.stop)
        res = arm.execute(traj)
        assert res.fault == ArmFault.STOP_REQUESTED and arm.fault is None and arm.read_state().state == 4
        traj = _move(arm, -DELTA * 3)
        n_before = len(arm.sent_log)
        _after_samples(arm, arm.hold)
        res = arm.execute(traj)
        assert res.fault == ArmFault.HOLD_REQUESTED and arm.fault is None
        sent = np.array([q for _, q in arm.sent_log[n_before:]])
        steps = np.max(np.abs(np.diff(sent, axis=0)), axis=1)
        assert steps[-1] < 0.2 * steps.max()  # decelerated to rest, not dropped dead


def test_config_validation():
    with pytest.raises(ValueError, match="time_scale"):
        SimArmConfig(time_scale=-1)
