"""The UNMODIFIED xarm-python-sdk against the fake controller on a real loopback address (real ports)."""
from __future__ import annotations

import socket
import time

import numpy as np
import pytest

from mocks.fake_xarm_controller import (C23_JOINT_LIMIT, C24_SPEED_LIMIT, FakeControllerBindError,
                                        FakeXArmConfig, FakeXArmController)

pytestmark = pytest.mark.root


@pytest.fixture
def fake():
    try:
        f = FakeXArmController.on_free_loopback(config=FakeXArmConfig(report_rich_hz=20.0))
    except FakeControllerBindError as e:
        pytest.skip(f"fake xArm controller needs ports 502/30001-30003 on 127.0.0.N: {e}")
    yield f
    f.stop()


def _api(host: str, report_type: str = "real"):
    from xarm.wrapper import XArmAPI
    previous = socket.getdefaulttimeout()
    try:
        return XArmAPI(host, is_radian=True, forbid_uds=True, report_type=report_type)
    finally:
        socket.setdefaulttimeout(previous)


def _wait(pred, timeout_s: float = 2.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.01)
    return pred()


@pytest.mark.parametrize("report_type", ["real", "normal", "rich"])
def test_sdk_connects_and_reads_reports(fake, report_type):
    api = _api(fake.host, report_type)
    try:
        assert api.connected
        assert api.axis == 6 and api.device_type == 6
        assert api.version_number == (2, 5, 0)
        assert _wait(lambda: np.allclose(api.angles[:6], fake.q, atol=1e-6))
        names = [c.name for c in fake.command_log()]
        assert names[0] == "GET_VERSION"
        code, q = api.get_servo_angle(is_radian=True)
        assert code == 0 and np.allclose(q[:6], fake.q, atol=1e-6)
        if report_type != "real":  # only normal/rich reports carry the error code
            fake.inject_error(31)
            assert _wait(lambda: api.error_code == 31)
    finally:
        api.disconnect()


def test_servo_stream_moves_the_plant_within_its_speed_limit(fake):
    api = _api(fake.host)
    try:
        assert api.motion_enable(True) == 0 and api.set_mode(1) == 0 and api.set_state(0) == 0
        assert _wait(lambda: api.mode == 1 and api.state in (1, 2))
        q = fake.q
        for _ in range(20):
            q[0] += 0.01
            assert api.set_servo_angle_j(q.tolist(), is_radian=True) == 0
            time.sleep(0.004)
        assert _wait(lambda: abs(fake.q[0] - q[0]) < 1e-6)
        log = fake.servo_log()
        assert len(log) == 20 and all(r.accepted for r in log)
        assert np.allclose(log[-1].q, q, atol=1e-6)
        # A jump far ahead of the joints is more than the joints can follow: C24, state 4, refused after.
        far = q.copy()
        far[1] += 0.5
        api.set_servo_angle_j(far.tolist(), is_radian=True)
        assert fake.error_code == C24_SPEED_LIMIT and fake.state == 4
        assert api.set_servo_angle_j(q.tolist(), is_radian=True) == 1  # SDK: "controller has an error"
        assert api.get_err_warn_code() == (0, [C24_SPEED_LIMIT, 0])
        # Recovery sequence from DRIVERS.md: clean_error -> motion_enable -> set_mode -> set_state(0).
        api.clean_error()
        api.motion_enable(True)
        api.set_mode(1)
        api.set_state(0)
        assert fake.error_code == 0 and _wait(lambda: api.state in (1, 2))
        assert api.set_servo_angle_j(q.tolist(), is_radian=True) == 0
    finally:
        api.disconnect()


def test_a_descheduled_plant_thread_does_not_make_the_joints_lag(monkeypatch):
    """The real box runs in real time; the fake's plant thread may be descheduled on a loaded host. The plant
    integrates the time that passed before every command and report, so a servo stream within the speed limit
    is followed even with the plant thread never running (it once raised C24 on a host at load 23)."""
    monkeypatch.setattr(FakeXArmController, "_plant_loop", lambda self: self._stop.wait())  # never steps
    try:
        fake = FakeXArmController.on_free_loopback(config=FakeXArmConfig(report_rich_hz=20.0))
    except FakeControllerBindError as e:
        pytest.skip(f"fake xArm controller needs ports 502/30001-30003 on 127.0.0.N: {e}")
    api = _api(fake.host)
    try:
        assert api.motion_enable(True) == 0 and api.set_mode(1) == 0 and api.set_state(0) == 0
        q = fake.q
        for _ in range(40):  # 0.4 rad in 0.4 s: 1 rad/s, well inside 3.14 rad/s, far beyond the 0.15 rad lag limit
            q[0] += 0.01
            assert api.set_servo_angle_j(q.tolist(), is_radian=True) == 0
            time.sleep(0.01)
        assert fake.error_code == 0
        assert _wait(lambda: abs(fake.q[0] - q[0]) < 1e-6)  # reports advance the plant to the target
    finally:
        api.disconnect()
        fake.stop()


def test_servo_target_outside_controller_limits_raises_c23(fake):
    from xarm.wrapper import XArmAPI
    previous = socket.getdefaulttimeout()
    api = XArmAPI(fake.host, is_radian=True, forbid_uds=True, report_type="real", check_joint_limit=False)
    socket.setdefaulttimeout(previous)
    try:
        api.motion_enable(True)
        api.set_mode(1)
        api.set_state(0)
        assert _wait(lambda: api.mode == 1)
        q = fake.q
        q[2] = 0.3  # joint3 upper limit is 0.191986 rad
        api.set_servo_angle_j(q.tolist(), is_radian=True)
        assert fake.error_code == C23_JOINT_LIMIT and fake.is_holding()
    finally:
        api.disconnect()


def test_online_trajectory_mode_6_retargets(fake):
    api = _api(fake.host)
    try:
        api.motion_enable(True)
        api.set_mode(6)
        api.set_state(0)
        assert _wait(lambda: api.mode == 6)
        q = fake.q
        goal = q.copy()
        goal[0] += 0.4
        assert api.set_servo_angle(angle=goal.tolist(), speed=2.0, mvacc=20.0, wait=False, is_radian=True) == 0
        time.sleep(0.1)
        goal2 = q.copy()
        goal2[0] -= 0.1  # interrupts the running move
        assert api.set_servo_angle(angle=goal2.tolist(), speed=2.0, mvacc=20.0, wait=False, is_radian=True) == 0
        assert _wait(lambda: abs(fake.q[0] - goal2[0]) < 1e-6 and fake.is_holding())
        assert np.max(np.abs(fake.qd)) == 0.0 and fake.state == 2
    finally:
        api.disconnect()


def test_disconnect_and_hung_reply_are_seen_by_the_sdk(fake):
    api = _api(fake.host)
    try:
        api.set_timeout(0.2)
        fake.hang(0.5)
        t0 = time.monotonic()
        code, _ = api.get_state()
        assert code == 3 and time.monotonic() - t0 >= 0.15  # reply timeout
        assert not fake.command_log()[-1].answered
        time.sleep(0.4)
        assert api.get_state()[0] == 0
        fake.drop_connections()
        assert _wait(lambda: not api.connected, 3.0)
        assert api.get_state()[0] == -1
    finally:
        api.disconnect()


def test_a_gated_servo_reply_waits_for_the_test_and_the_others_do_not(fake):
    """gate_servo(3, until): the 3rd servo-j command is executed at once but answered only once until() is
    true; the SDK (which waits for every servo-j reply) is held there, the 1st, 2nd and 4th pass freely."""
    import threading

    api = _api(fake.host)
    try:
        assert api.motion_enable(True) == 0 and api.set_mode(1) == 0 and api.set_state(0) == 0
        assert _wait(lambda: api.mode == 1 and api.state in (1, 2))
        release, asked = threading.Event(), []
        fake.gate_servo(3, lambda: asked.append(len(fake.servo_log())) or release.is_set())
        q = fake.q
        codes: list[int] = []

        def stream() -> None:
            for _ in range(4):
                q[0] += 0.002
                codes.append(api.set_servo_angle_j(q.tolist(), is_radian=True))
        th = threading.Thread(target=stream, daemon=True)
        th.start()
        assert _wait(lambda: len(asked) > 0, 10.0)
        assert len(fake.servo_log()) == 3 and len(codes) == 2  # the 3rd executed, its reply held
        assert asked[0] == 3
        release.set()
        th.join(10.0)
        assert codes == [0, 0, 0, 0] and len(fake.servo_log()) == 4
    finally:
        api.disconnect()


def test_a_gated_command_is_matched_by_register_and_params(fake):
    """gate_command(SET_STATE, until, params=(0,)): set_state(4) is answered at once, the next set_state(0) is
    executed at once (the state is standby while its reply waits) and answered once until() is true."""
    import threading

    from mocks.fake_xarm_controller import REG_SET_STATE

    api = _api(fake.host)
    try:
        assert api.motion_enable(True) == 0 and api.set_mode(1) == 0
        release, held = threading.Event(), threading.Event()
        fake.gate_command(REG_SET_STATE, lambda: held.set() or release.is_set(), params=(0,))
        assert api.set_state(4) == 0 and not held.is_set()
        codes: list[int] = []
        th = threading.Thread(target=lambda: codes.append(api.set_state(0)), daemon=True)
        th.start()
        assert held.wait(10.0)
        assert fake.state == 2 and codes == []  # executed, reply held
        release.set()
        th.join(10.0)
        assert codes == [0]
    finally:
        api.disconnect()


def test_bind_failure_names_the_reason():
    with pytest.raises(ValueError, match="loopback"):
        FakeXArmController("10.0.0.1")
    try:
        first = FakeXArmController.on_free_loopback()
    except FakeControllerBindError as e:
        assert "502" in str(e) or "cannot bind" in str(e)
        return
    try:
        with pytest.raises(FakeControllerBindError, match="cannot bind"):
            FakeXArmController(first.host).start()
    finally:
        first.stop()
