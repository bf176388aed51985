"""XArmDriver + the real, unmodified xarm-python-sdk against the fake controller on 127.0.0.N (real ports).

Every test against the `fake` fixture runs twice: with an older xArm6 (SN XI1200..., type-6 joint limits) and
with a 1305-series unit (narrower J2/J3 limits), as the SDK distinguishes them by serial number."""
from __future__ import annotations

import logging
import socket
import threading
import time

import numpy as np
import pytest

from drivers.arm import Arm, ArmFault, ArmFaultError, TargetRejected
from drivers.arm_checks import time_scaled
from drivers.joint_motion import point_to_point
from drivers.xarm_arm import XArmConfig, XArmDriver
from mocks.fake_xarm_controller import (NEW_SERIES_SN, OLD_SERIES_SN, FakeControllerBindError, FakeXArmConfig,
                                        FakeXArmController)
from robot_model.trajectory import TimedTrajectory
from robot_model.xarm6 import XARM6_LIMITS, limits_for_table
from tests.drivers.test_arm_checks import overshooting_trajectory

pytestmark = pytest.mark.root

DELTA = np.array([0.25, 0.15, -0.15, 0.1, 0.1, -0.2])


SERIES = pytest.mark.parametrize("serial", [OLD_SERIES_SN, NEW_SERIES_SN], ids=["sn1200", "sn1305"])


def _start_fake(**cfg) -> FakeXArmController:
    try:
        return FakeXArmController.on_free_loopback(config=FakeXArmConfig(**cfg))
    except FakeControllerBindError as e:
        pytest.skip(f"fake xArm controller needs ports 502/30001-30003 on 127.0.0.N: {e}")


@pytest.fixture(params=[OLD_SERIES_SN, NEW_SERIES_SN], ids=["sn1200", "sn1305"])
def fake(request):
    f = _start_fake(serial_number=request.param)
    yield f
    f.stop()


#: Watchdog, SDK reply timeout and mode-switch wait of the tests' drivers. The machine running the tests may be
#: loaded by other jobs: a stream thread descheduled for 117 ms tripped a 100 ms watchdog (2 busy cores), and
#: with the suite on two xdist workers beside two CPU-bound processes (4 runnable on 2 cores) a 1 s watchdog
#: tripped during a hold and the 2 s wait for the ready state ran out after a stop (the fake controller is a
#: thread of the test process). 3 s without progress and a 10 s ready wait are far beyond any scheduler
#: hiccup; the tests that trip them on purpose set their own values or hang the fake for good.
TEST_WATCHDOG_S = 3.0
TEST_CALL_TIMEOUT_S = 2.0
TEST_MODE_SWITCH_TIMEOUT_S = 10.0


def _driver(fake, **kw) -> XArmDriver:
    period = 1.0 / (kw.get("online_rate_hz", XArmConfig.online_rate_hz) if kw.get("control_mode") == "online"
                    else kw.get("stream_rate_hz", XArmConfig.stream_rate_hz))
    kw.setdefault("watchdog_cycles", round(TEST_WATCHDOG_S / period))
    kw.setdefault("call_timeout_s", TEST_CALL_TIMEOUT_S)
    kw.setdefault("mode_switch_timeout_s", TEST_MODE_SWITCH_TIMEOUT_S)
    kw.setdefault("max_stream_lag_s", 3.0)
    cfg = XArmConfig(ip=fake.host, **{k: v for k, v in kw.items() if k != "workspace_check"})
    drv = XArmDriver(cfg, **({"workspace_check": kw.pop("workspace_check")} if "workspace_check" in kw else {}))
    drv.connect()
    return drv


@pytest.fixture
def driver(fake):
    drv = _driver(fake, stream_rate_hz=250.0)
    yield drv
    drv.disconnect()


def _move(drv, delta=DELTA, dt=0.004) -> TimedTrajectory:
    q0 = drv.read_state().q
    return point_to_point(q0, q0 + delta, XARM6_LIMITS, dt_s=dt)


def _during_stream(fake, action, after_samples: int = 20, until=None, **kwargs) -> None:
    """Do action(**kwargs) when the fake receives the `after_samples`-th next servo command, before it answers
    that command: the action lands at that point of the stream whatever the load. A fixed timer can fire
    before the stream starts or after it ends, and a count of samples received may never be reached: samples
    due while the stream was descheduled are skipped (seen: 35 of 187 sent at load ~30). `after_samples`
    stays below the fewest samples a stream of _move() can send (its largest joint step over the speed
    limit's step: ~20, skips or not).

    until None: an action on the fake or on a process, done in the fake's connection thread itself. A call on
    the driver (stop, hold: they return only after the stream ends, which that reply holds up) runs on a
    thread, and the reply waits until until() says the request was made (at most 30 s)."""
    if until is None:
        done: list[bool] = []

        def act_once() -> bool:
            if not done:
                done.append(True)
                action(**kwargs)
            return True
        fake.gate_servo(after_samples, act_once)
        return
    reached = threading.Event()
    fake.gate_servo(after_samples, lambda: reached.set() or until())
    threading.Thread(target=lambda: reached.wait(30.0) and action(**kwargs), name="during-stream",
                     daemon=True).start()


def _requested(driver, what: str):
    """until() for _during_stream: stop() or hold() was asked of `driver` and, with a stream process, handed to
    it (the request the process reads before each sample). Those calls return only after the stream ends,
    which the gated reply itself holds up."""
    from drivers.xarm_stream_process import REQUEST_ABORT, REQUEST_HOLD

    def until() -> bool:
        asked = driver._abort is not None if what == "stop" else driver._hold_requested
        proc = driver._stream_proc if driver.cfg.stream_process else None
        return asked and (proc is None or proc.request.value == (REQUEST_ABORT if what == "stop" else REQUEST_HOLD))
    return until


def _twice_as_fast(t: TimedTrajectory) -> TimedTrajectory:
    return TimedTrajectory(t.t_s * 0.5, t.q, t.qd * 2, t.qdd * 4)


def _lying_qd(t: TimedTrajectory) -> TimedTrajectory:
    """q run twice as fast while qd/qdd claim the original (legal) speed: only the step check sees it."""
    return TimedTrajectory(t.t_s * 0.5, t.q, t.qd, np.zeros_like(t.qdd))


def _wait(pred, timeout_s=2.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.01)
    return pred()


def test_driver_is_an_arm_and_restores_the_default_socket_timeout(fake):
    socket.setdefaulttimeout(None)
    drv = _driver(fake)
    try:
        assert isinstance(drv, Arm)
        assert socket.getdefaulttimeout() is None  # the SDK had set 1 s process-wide
        st = drv.read_state()
        assert st.mode == 1 and st.state in (1, 2) and st.error_code == 0
        assert np.allclose(st.q, fake.q, atol=1e-6)
        names = [c.name for c in fake.command_log()]
        assert names[0] == "GET_VERSION" and "MOTION_EN" in names and "SET_MODE" in names
    finally:
        drv.disconnect()


def test_streamed_trajectory_arrives_within_tolerance_and_never_exceeds_limits(fake, driver):
    traj = _move(driver)
    fake.clear_logs()
    res = driver.execute(traj)
    assert res.ok, res.message
    log = fake.servo_log()
    expected = traj.resampled(0.004)
    # Every sample arrives, except those the stream skipped after a stall on a loaded machine (the
    # missed-cycle policy, tests/drivers/test_stream_schedule.py); those that arrive are planned samples, in order.
    assert len(log) == res.samples_sent == expected.n_samples - res.samples_skipped
    received = np.array([r.q for r in log])
    assert all(r.accepted for r in log)
    index = np.argmin(np.abs(received[:, None, :] - expected.q[None, :, :]).max(axis=2), axis=1)
    assert np.max(np.abs(received - expected.q[index])) < 1e-5  # fp32 on the wire
    assert np.all(np.diff(index) >= 0)  # in order (the last samples of a move can be equal)
    assert np.max(np.abs(received[-1] - expected.q[-1])) < 1e-5
    steps = np.abs(np.diff(received, axis=0))
    assert np.all(steps <= XARM6_LIMITS.velocity * 0.004 * 1.01 + 1e-6)
    assert np.all(received >= XARM6_LIMITS.lower) and np.all(received <= XARM6_LIMITS.upper)
    stamps = np.array([r.stamp_ns for r in log])
    assert np.all(np.diff(stamps) > 0)
    assert np.max(np.abs(fake.q - traj.q_end)) < 1e-4
    assert np.max(np.abs(res.final_q - traj.q_end)) <= driver.cfg.goal_tolerance_rad
    assert res.send_jitter_s.size == res.samples_sent
    assert np.allclose(driver.commanded_q, traj.q_end)  # the next motion integrates from here
    driver.stop()
    assert driver.commanded_q is None  # after a stop only the measured joints are known


def test_speed_scale_slows_the_stream_down(fake, driver):
    traj = _move(driver, DELTA * 0.4)
    fake.clear_logs()
    res = driver.execute(traj, speed_scale=0.5)
    assert res.ok, res.message
    received = np.array([r.q for r in fake.servo_log()])
    assert len(received) == time_scaled(traj, 0.5).resampled(0.004).n_samples - res.samples_skipped  # twice as long
    # twice as many samples planned; on a loaded host the stream skips the ones whose deadline passed
    assert len(received) + res.samples_skipped > 1.9 * traj.resampled(0.004).n_samples
    assert np.max(np.abs(np.diff(received, axis=0))) <= np.max(XARM6_LIMITS.velocity) * 0.5 * 0.004 * 1.01


@pytest.mark.parametrize("make_bad, match", [
    (lambda t: point_to_point(t.q[0], t.q[0] + np.array([0, 0, 1.2, 0, 0, 0]), XARM6_LIMITS), "outside"),
    (lambda t: _twice_as_fast(point_to_point(t.q[0], t.q[0] + np.array([2.0, 0, 0, 0, 0, 0]), XARM6_LIMITS)),
     "velocity"),
    (lambda t: _lying_qd(point_to_point(t.q[0], t.q[0] + np.array([2.0, 0, 0, 0, 0, 0]), XARM6_LIMITS)),
     "step"),
    (lambda t: TimedTrajectory(t.t_s, t.q + 0.05, t.qd, t.qdd), "starts"),
    # in limits at every stored sample, outside between them: only the streamed-sample check refuses it
    (lambda t: overshooting_trajectory(t.q[0]), r"streamed sample \d+ .* outside"),
])
def test_out_of_limit_targets_are_refused_before_sending(fake, driver, make_bad, match):
    bad = make_bad(_move(driver))
    fake.clear_logs()
    with pytest.raises(TargetRejected, match=match):
        driver.execute(bad)
    assert fake.servo_log() == []
    assert driver.fault is None


def test_workspace_hook_refuses_before_sending(fake):
    drv = _driver(fake, workspace_check=lambda q: q[0] < 0.1)
    try:
        traj = _move(drv)
        fake.clear_logs()
        with pytest.raises(TargetRejected, match="workspace"):
            drv.execute(traj)
        assert fake.servo_log() == []
    finally:
        drv.disconnect()


def _assert_held_and_recoverable(fake, driver, fault: ArmFault):
    assert driver.fault is not None and driver.fault.fault == fault
    assert _wait(fake.is_holding)
    q_held = fake.q
    time.sleep(0.05)
    assert np.allclose(fake.q, q_held)  # nothing moves while the fault is latched
    with pytest.raises(ArmFaultError, match=fault.value):
        driver.execute(TimedTrajectory.stationary(driver.read_state().q))
    driver.clear_faults()
    assert driver.fault is None and fake.error_code == 0
    res = driver.execute(_move(driver, -DELTA * 0.2))
    assert res.ok, res.message


@pytest.mark.parametrize("code, fault", [(24, ArmFault.SPEED_LIMIT), (31, ArmFault.COLLISION),
                                         (23, ArmFault.JOINT_LIMIT)])
def test_injected_controller_errors_end_held_named_and_recoverable(fake, driver, code, fault):
    faults = []
    driver.add_fault_listener(faults.append)
    fake.inject_error(code, after_servo_commands=25)
    res = driver.execute(_move(driver))
    assert not res.ok and res.fault == fault and res.error_code == code
    assert f"C{code}" in res.message
    assert fake.state == 4
    assert [f.fault for f in faults] == [fault]
    _assert_held_and_recoverable(fake, driver, fault)


@pytest.mark.parametrize("watchdog_s, call_timeout_s, fault", [(0.4, 1.2, ArmFault.STREAM_STALLED),
                                                             (2.5, 0.25, ArmFault.CALL_TIMEOUT)])
def test_hung_reply_stops_the_arm_and_says_the_stop_was_confirmed(fake, watchdog_s, call_timeout_s, fault):
    """A controller that stops answering for 1.5 s: the watchdog or the SDK's reply timeout, whichever is
    first (by at least 0.8 s, so load cannot swap them), ends the stream; once the controller answers again
    the stop is confirmed, and the message says so."""
    driver = _driver(fake, stream_rate_hz=250.0, watchdog_cycles=round(watchdog_s * 250.0),
                     call_timeout_s=call_timeout_s, stop_timeout_s=5.0)
    try:
        _during_stream(fake, fake.hang, after_samples=12, duration_s=1.5)
        res = driver.execute(_move(driver))
        assert not res.ok and res.fault == fault
        assert res.stop_confirmed is True and "confirmed state 4" in res.message
        assert fake.state == 4
        assert any(not c.answered for c in fake.command_log())
        assert any(c.name == "SET_STATE" and c.params == (4,) and c.answered for c in fake.command_log())
        _assert_held_and_recoverable(fake, driver, fault)
    finally:
        driver.disconnect()


def test_disconnect_mid_stream_is_named_and_recovered_by_reconnecting(fake, driver):
    _during_stream(fake, fake.drop_connections)
    res = driver.execute(_move(driver))
    assert not res.ok and res.fault == ArmFault.DISCONNECTED
    assert not driver.connected
    _assert_held_and_recoverable(fake, driver, ArmFault.DISCONNECTED)
    assert driver.connected


def test_external_stop_mid_stream_is_named(fake, driver):
    _during_stream(fake, fake.external_command, state=4)  # stop pressed in Studio
    res = driver.execute(_move(driver))
    assert not res.ok and res.fault == ArmFault.STOPPED
    _assert_held_and_recoverable(fake, driver, ArmFault.STOPPED)


@pytest.mark.filterwarnings("ignore:The 'warn' method is deprecated:DeprecationWarning")  # the SDK's own
def test_external_mode_change_mid_stream_is_named(fake, driver):
    # In mode 0 set_servo_angle_j returns 0 and only logs "The mode may be incorrect": the driver's own
    # mode check must catch it.
    _during_stream(fake, fake.external_command, mode=0)  # another client set mode 0
    res = driver.execute(_move(driver))
    assert not res.ok and res.fault == ArmFault.MODE_CHANGED and "mode 0" in res.message
    assert fake.state == 4
    _assert_held_and_recoverable(fake, driver, ArmFault.MODE_CHANGED)
    assert fake.mode == 1


def test_stop_request_stops_now_and_latches_nothing(fake, driver):
    _during_stream(fake, driver.stop, after_samples=12, until=_requested(driver, "stop"))
    res = driver.execute(_move(driver))
    assert not res.ok and res.fault == ArmFault.STOP_REQUESTED
    assert fake.state == 4 and driver.fault is None
    assert driver.execute(_move(driver, DELTA * 0.1)).ok  # re-enters servo mode by itself


class _OnLogRecord(logging.Handler):
    """Sets `event` when a record containing `text` is logged."""

    def __init__(self, text: str, event: threading.Event) -> None:
        super().__init__(logging.DEBUG)
        self.text, self.event = text, event

    def emit(self, record: logging.LogRecord) -> None:
        if self.text in record.getMessage():
            self.event.set()


def test_a_stop_still_being_sent_is_not_overtaken_by_the_next_move(fake, driver, caplog):
    """A stop() from another thread ends the stream at once (the execution confirms state 4 itself), but the
    caller's own set_state(4) shares the SDK's command lock with every other thread: in busy CI runs it reached
    the controller 35 ms after the move had returned, after the next execute()'s motion_enable / set_mode /
    set_state(0), and the arm stood stopped (the next move: MODE_CHANGED after the mode-switch wait; or its
    first sample met state 4). Here that set_state(4) is held until the next execute() has either sent its
    set_state(0) (the race, made certain) or said it waits for the stop in progress; the move must then run,
    after the stop, and latch nothing."""
    api = driver._api
    real_set_state = api.set_state
    moved_on, waiting = threading.Event(), threading.Event()
    enabled_before: list[int] = []

    def reenabled() -> bool:
        return sum(c.name == "SET_STATE" and c.params == (0,) for c in fake.command_log()) > enabled_before[0]

    def late_set_state(state=0):
        if state == 4 and threading.current_thread().name == "during-stream" and not waiting.is_set():
            moved_on.wait(30.0)
            deadline = time.monotonic() + 30.0
            while not (waiting.is_set() or reenabled()) and time.monotonic() < deadline:
                time.sleep(0.001)
        return real_set_state(state)

    api.set_state = late_set_state
    handler = _OnLogRecord("waiting for the stop in progress", waiting)
    caplog.set_level(logging.INFO, logger="drivers.xarm_arm")
    logging.getLogger("drivers.xarm_arm").addHandler(handler)
    try:
        _during_stream(fake, driver.stop, after_samples=12, until=_requested(driver, "stop"))
        res = driver.execute(_move(driver))
        assert res.fault == ArmFault.STOP_REQUESTED and fake.state == 4
        mark = len(fake.command_log())
        enabled_before.append(sum(c.name == "SET_STATE" and c.params == (0,) for c in fake.command_log()))
        moved_on.set()
        res = driver.execute(_move(driver, DELTA * 0.1))
        assert res.ok, res.message
        assert driver.fault is None
        assert [c.params[0] for c in fake.command_log()[mark:] if c.name == "SET_STATE"] == [4, 0]  # stop first
    finally:
        moved_on.set()
        waiting.set()
        logging.getLogger("drivers.xarm_arm").removeHandler(handler)


def test_a_stop_while_the_move_enables_the_arm_ends_it_before_its_first_sample(fake, driver):
    """stop() while execute() is still switching the stopped arm back on (its set_state(0) done, the reports
    not yet seen) ends that execution: STOP_REQUESTED, not one sample sent, nothing latched, the arm stopped.
    Without it the stop's set_state(4) landed after the set_state(0) and the move latched MODE_CHANGED (or
    STOPPED at its first sample), or streamed on after a set_state(0) that overtook the stop."""
    from mocks.fake_xarm_controller import REG_SET_STATE

    assert driver.stop()  # idle: the next execute() must enable the arm again (set_state(0))
    made = getattr(driver, "_stop_seq", None)
    reached = threading.Event()
    stopper = threading.Thread(target=lambda: reached.wait(30.0) and driver.stop(), name="stopper", daemon=True)
    stopper.start()
    # set_state(0) is answered once the stop() was made (its set_state(4) then waits for the SDK's lock), at
    # the latest after 1.5 s (within the SDK's reply timeout; a driver that does not count stops waits that long)
    fake.gate_command(REG_SET_STATE, lambda: reached.set() or getattr(driver, "_stop_seq", made) != made,
                      params=(0,), timeout_s=0.75 * TEST_CALL_TIMEOUT_S)
    servo_before = len(fake.servo_log())
    res = driver.execute(_move(driver))
    stopper.join(30.0)
    assert res.fault == ArmFault.STOP_REQUESTED and driver.fault is None, res.message
    assert res.samples_sent == 0 and len(fake.servo_log()) == servo_before
    assert fake.state == 4
    assert driver.execute(_move(driver, DELTA * 0.1)).ok


def test_hold_request_decelerates_smoothly_and_holds(fake, driver):
    traj = _move(driver)
    fake.clear_logs()
    _during_stream(fake, driver.hold, after_samples=12, until=_requested(driver, "hold"))
    res = driver.execute(traj)
    assert res.fault == ArmFault.HOLD_REQUESTED and driver.fault is None
    received = np.array([r.q for r in fake.servo_log()])
    steps = np.abs(np.diff(received, axis=0))
    assert len(received) < traj.resampled(0.004).n_samples
    assert np.all(steps <= XARM6_LIMITS.velocity * 0.004 * 1.01 + 1e-6)
    assert np.max(steps[-3:]) < 0.2 * np.max(steps)  # braked, not dropped dead
    assert _wait(fake.is_holding) and fake.state == 2  # holding in servo mode, not stopped


def test_error_while_idle_is_latched_by_the_monitor(fake, driver):
    faults = []
    driver.add_fault_listener(faults.append)
    fake.inject_error(31)
    assert _wait(lambda: driver.fault is not None)
    assert driver.fault.fault == ArmFault.COLLISION and faults[0].error_code == 31
    driver.clear_faults()
    assert driver.fault is None and driver.read_state().state in (1, 2)


def test_online_trajectory_mode_reaches_the_goal(fake):
    drv = _driver(fake, control_mode="online", online_rate_hz=25.0)
    try:
        assert drv.read_state().mode == 6
        traj = _move(drv, DELTA * 0.5)
        res = drv.execute(traj)
        assert res.ok, res.message
        moves = [c for c in fake.command_log() if c.name == "MOVE_JOINT"]
        # every target sent, or skipped because its deadline passed while this (loaded) host was stalled
        assert len(moves) + res.samples_skipped == traj.resampled(1 / 25.0).n_samples
        assert np.max(np.abs(fake.q - traj.q_end)) < drv.cfg.goal_tolerance_rad
    finally:
        drv.disconnect()


def test_config_validation():
    with pytest.raises(ValueError, match="stream_rate_hz"):
        XArmConfig(stream_rate_hz=500)
    with pytest.raises(ValueError, match="control_mode"):
        XArmConfig(control_mode="velocity")
    with pytest.raises(ValueError, match="watchdog_cycles"):
        XArmConfig(watchdog_cycles=1)


def test_error_present_at_connect_latches_until_cleared(fake):
    fake.inject_error(22)  # self-collision left over from before
    drv = _driver(fake)
    try:
        assert drv.fault is not None and drv.fault.fault == ArmFault.SELF_COLLISION
        with pytest.raises(ArmFaultError, match="SELF_COLLISION"):
            drv.execute(TimedTrajectory.stationary(drv.read_state().q))
        drv.clear_faults()
        assert drv.read_state().mode == 1 and drv.execute(TimedTrajectory.stationary(drv.read_state().q)).ok
    finally:
        drv.disconnect()


def test_unreachable_controller_raises_a_connection_error():
    from drivers.arm import ArmConnectionError
    drv = XArmDriver(XArmConfig(ip="127.0.0.1"))  # nothing listens on 127.0.0.1:502 here (fakes use .20+)
    with pytest.raises(ArmConnectionError, match="127.0.0.1"):
        drv.connect()


def test_limit_table_follows_the_connected_arm(fake):
    drv = XArmDriver(XArmConfig(ip=fake.host))
    assert drv.limits.upper[1] == pytest.approx(XARM6_LIMITS.upper[1])  # not connected: the narrowest table
    drv.connect()
    try:
        expected = "xarm6-sn1305" if fake.cfg.serial_number == NEW_SERIES_SN else "xarm6-type6"
        assert drv.limit_table == expected
        assert drv.identity["serial"] == fake.cfg.serial_number and drv.identity["firmware"] == "2.5.0"
        assert np.allclose(drv.limits.upper, limits_for_table(expected).upper)
    finally:
        drv.disconnect()


@SERIES
def test_target_outside_the_connected_arms_table_is_refused_before_sending(serial):
    """J2 = 2.06 rad is inside the type-6 table but outside the 1305 series' (2.0246): the new arm must refuse it
    before sending anything, never let the SDK refuse a sample mid-stream; the old arm moves there."""
    fake = _start_fake(serial_number=serial, initial_q_rad=(0.0, 1.9, -1.0, 0.0, 0.0, 0.0))
    drv = _driver(fake, stream_rate_hz=250.0)
    try:
        q0 = drv.read_state().q
        traj = point_to_point(q0, q0 + np.array([0, 0.16, 0, 0, 0, 0]), limits_for_table("xarm6-type6"), dt_s=0.004)
        fake.clear_logs()
        if serial == NEW_SERIES_SN:
            with pytest.raises(TargetRejected, match="joint2"):
                drv.execute(traj)
            assert fake.servo_log() == [] and drv.fault is None
        else:
            res = drv.execute(traj)
            assert res.ok, res.message
            assert fake.q[1] == pytest.approx(2.06, abs=drv.cfg.goal_tolerance_rad)
    finally:
        drv.disconnect()
        fake.stop()


def test_connect_to_a_silent_controller_gives_up_at_the_deadline(fake):
    from drivers.arm import ArmConnectionError

    fake.hang(None)  # accepts TCP, answers nothing (the SDK alone would retry for ~3.5 minutes)
    drv = XArmDriver(XArmConfig(ip=fake.host, connect_timeout_s=1.0))
    t0 = time.monotonic()
    with pytest.raises(ArmConnectionError, match=r"no answer within 1 s"):
        drv.connect()
    assert time.monotonic() - t0 < 4.0
    assert not drv.connected


def test_controller_that_stops_answering_mid_stream_is_reported_honestly(fake, driver):
    """A controller that never answers again: execute returns (bounded by the watchdog, the stop timeout and
    the call timeout, not the SDK's minutes of retries) and says the stop could not be confirmed, never "arm
    stopped"."""
    _during_stream(fake, fake.hang, after_samples=12, duration_s=None)
    t0 = time.monotonic()
    res = driver.execute(_move(driver))
    elapsed = time.monotonic() - t0
    assert not res.ok and res.fault in (ArmFault.STREAM_STALLED, ArmFault.CALL_TIMEOUT)
    assert res.stop_confirmed is False
    assert "NOT confirmed" in res.message and "arm stopped" not in res.message
    # A bounded wait, not a timing goal: ~5 s of bounds (watchdog 1 + stop 2 + call 2) took 7 s at load ~35;
    # the SDK retrying on its own would take minutes.
    assert elapsed < 60.0
    assert driver.fault is not None
    fake.unhang()
    driver.clear_faults()
    assert driver.execute(_move(driver, -DELTA * 0.2)).ok


def test_a_slow_controller_stops_the_move_instead_of_stretching_it(fake):
    """Every reply 20 ms late at a 4 ms period: not hung (the watchdog sees progress), but the move would take
    five times its planned time. It is stopped once it is max_stream_lag_s behind, and says why."""
    driver = _driver(fake, stream_rate_hz=250.0, max_stream_lag_s=0.5, call_timeout_s=0.5)
    try:
        traj = _move(driver)
        fake.slow_replies(0.02)
        t0 = time.monotonic()
        res = driver.execute(traj)
        elapsed = time.monotonic() - t0
        assert not res.ok and res.fault == ArmFault.STREAM_STALLED and "answers too slowly" in res.message
        assert res.samples_sent < traj.resampled(0.004).n_samples
        assert res.stop_confirmed is True and "confirmed state 4" in res.message
        assert elapsed < 5 * traj.duration_s  # it did not stream the whole stretched move
        fake.slow_replies(0.0)
        _assert_held_and_recoverable(fake, driver, ArmFault.STREAM_STALLED)
    finally:
        driver.disconnect()


def test_a_report_parsed_late_after_a_stop_does_not_skip_entering_the_mode(fake, driver):
    """Under load the SDK's report thread can parse a report composed before stop() after it: `arm.state` then
    reads standby while the controller is stopped. The next execute asks the controller (GET_STATE) and
    re-enters servo mode instead of streaming into state 4 (seen: "stream sample 0: controller not ready")."""
    driver.stop()
    assert fake.state == 4
    driver._api._arm._state = 2      # SIMULATED: the late report's standby
    fake.clear_logs()
    res = driver.execute(_move(driver, DELTA * 0.1))
    assert res.ok, res.message
    assert "SET_STATE" in [c.name for c in fake.command_log()]
