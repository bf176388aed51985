"""XArmDriver with stream_process=True: the stream runs in a process of its own (drivers/xarm_stream_process.py)
on a second SDK connection, against the fake controller on 127.0.0.N (real ports, unmodified SDK).

The fault tests of test_xarm_driver.py run here again, unchanged, with this module's `driver` fixture (one
serial-number series: the limit tables are the thread path's business)."""
from __future__ import annotations

import os
import threading
import time

import numpy as np
import pytest

from drivers.arm import ArmFault
from drivers.realtime import apply_realtime_priority
from mocks.fake_xarm_controller import OLD_SERIES_SN
from tests.drivers.test_xarm_driver import (  # noqa: F401 - collected here again with this module's fixtures
    DELTA, _driver, _during_stream, _move, _start_fake, _wait,
    test_controller_that_stops_answering_mid_stream_is_reported_honestly,
    test_disconnect_mid_stream_is_named_and_recovered_by_reconnecting,
    test_external_mode_change_mid_stream_is_named, test_external_stop_mid_stream_is_named,
    test_hold_request_decelerates_smoothly_and_holds, test_injected_controller_errors_end_held_named_and_recoverable,
    test_stop_request_stops_now_and_latches_nothing,
    test_streamed_trajectory_arrives_within_tolerance_and_never_exceeds_limits)

pytestmark = pytest.mark.root


@pytest.fixture
def fake():
    f = _start_fake(serial_number=OLD_SERIES_SN)
    yield f
    f.stop()


@pytest.fixture
def driver(fake):
    drv = _driver(fake, stream_rate_hz=250.0, stream_process=True)
    yield drv
    drv.disconnect()


def _pid_gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    try:  # a zombie of ours (already reaped by multiprocessing in the normal case)
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split()[2] == "Z"
    except OSError:
        return True


def test_the_stream_comes_from_another_process_on_a_second_connection(fake, driver):
    proc = driver._stream_proc
    assert proc is not None and proc.alive() and proc.pid != os.getpid()
    # two command sockets (502) and two report sockets; the fake's accept thread registers a connection the
    # kernel already completed when it next runs (3 of 4 seen once at load ~5): a bounded wait, not a sleep
    deadline = time.monotonic() + 10.0
    while fake.n_clients < 4 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert fake.n_clients >= 4
    res = driver.execute(_move(driver))
    assert res.ok, res.message
    assert res.samples_sent + res.samples_skipped == _move(driver).resampled(0.004).n_samples
    assert np.allclose(driver.commanded_q, fake.servo_log()[-1].q, atol=1e-5)
    pid = proc.pid
    driver.disconnect()
    assert _wait(lambda: _pid_gone(pid), 5.0)


def test_the_watchdog_stops_the_arm_when_the_stream_process_is_stalled(fake):
    """The controller stops answering the stream's calls: the parent's watchdog, reading the child's progress
    from shared memory, stops the arm over the parent's own connection once the controller answers again."""
    driver = _driver(fake, stream_rate_hz=250.0, watchdog_cycles=100, call_timeout_s=1.2, stop_timeout_s=5.0,
                     stream_process=True)
    try:
        _during_stream(fake, fake.hang, after_samples=12, duration_s=1.5)
        res = driver.execute(_move(driver))
        assert not res.ok and res.fault == ArmFault.STREAM_STALLED
        assert res.stop_confirmed is True and fake.state == 4
        fake.unhang()
        driver.clear_faults()
        assert driver.execute(_move(driver, -DELTA * 0.2)).ok
    finally:
        driver.disconnect()


def test_a_terminals_ctrl_c_reaching_the_stream_process_leaves_the_stop_to_the_parent(fake, driver):
    """Ctrl-C on a terminal sends SIGINT to the whole process group, the stream process included: it streams
    on (the parent stops the arm and ends the stream), instead of dying mid-sample with a traceback."""
    import signal

    proc = driver._stream_proc
    _during_stream(fake, lambda: os.kill(proc.pid, signal.SIGINT), after_samples=12)
    res = driver.execute(_move(driver))
    assert res.ok, res.message
    assert proc.alive() and driver._stream_proc is proc
    assert driver.execute(_move(driver, -DELTA * 0.2)).ok


def test_a_stream_process_that_dies_is_a_fault_and_clear_faults_restarts_it(fake, driver):
    old = driver._stream_proc
    _during_stream(fake, old._proc.kill, after_samples=12)
    res = driver.execute(_move(driver))
    assert not res.ok and res.fault == ArmFault.SDK_ERROR and "stream process" in res.message
    assert res.stop_confirmed is True and fake.state == 4  # the parent stopped the arm itself
    driver.clear_faults()
    assert driver._stream_proc is not old and driver._stream_proc.alive()
    assert driver.execute(_move(driver, -DELTA * 0.2)).ok


def test_realtime_priority_says_in_one_line_what_the_thread_got():
    box = {}
    th = threading.Thread(target=lambda: box.setdefault("note", apply_realtime_priority(5)))
    th.start()
    th.join()
    note = box["note"]
    assert "\n" not in note
    assert note == "SCHED_FIFO priority 5" or "not permitted" in note
    assert apply_realtime_priority(0) == ""


def test_realtime_priority_and_spinning_are_refused_together():
    from drivers.xarm_arm import XArmConfig

    with pytest.raises(ValueError, match="spin_s"):
        XArmConfig(realtime_priority=10, spin_s=0.001)
    with pytest.raises(ValueError, match="realtime_priority"):
        XArmConfig(realtime_priority=100)


def test_the_field_defaults_stream_from_their_own_process_under_sched_fifo():
    from blightscout.config import FIELD_DEFAULT, load_config

    arm = load_config(FIELD_DEFAULT).arm
    assert arm.stream_process is True and arm.realtime_priority > 0 and arm.spin_s == 0
    assert arm.control_mode == "servo"


_SCRIPT = '''\
import sys
from drivers.xarm_arm import XArmConfig, XArmDriver
{guard}drv = XArmDriver(XArmConfig(ip=sys.argv[1], stream_process=True, mode_switch_timeout_s=5.0))
{indent}drv.connect()
{indent}print("connected", flush=True)
{indent}drv.disconnect()
'''


@pytest.mark.parametrize("guarded", [False, True], ids=["unguarded", "guarded"])
def test_a_user_script_without_a_main_guard_is_named_and_leaves_the_arm_as_found(tmp_path, fake, guarded):
    """A user's script that connects an XArmDriver at module level is re-run by the 'spawn' stream process: the
    child exits before it touches the controller, the parent says in one line what to do and puts the
    controller back as it found it (motors off, mode 0, state 4 at the fake's power-up). The same script under
    `if __name__ == "__main__":` connects."""
    import subprocess
    import sys
    from pathlib import Path

    script = tmp_path / "my_arm_script.py"
    script.write_text(_SCRIPT.format(guard='if __name__ == "__main__":\n    ' if guarded else "",
                                     indent="    " if guarded else ""))
    before = (fake.mode, fake.state, fake.enabled)
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2])}
    r = subprocess.run([sys.executable, str(script), fake.host], capture_output=True, text=True, timeout=120,
                       env=env, cwd=tmp_path)
    versions = [c for c in fake.command_log() if c.name == "GET_VERSION"]
    if guarded:
        assert r.returncode == 0 and "connected" in r.stdout, r.stderr
        assert len(versions) == 2  # the driver's connection and its stream process's
        return
    assert r.returncode == 1 and "connected" not in r.stdout
    last = r.stderr.strip().splitlines()[-1]
    assert "ArmConnectionError" in last and f"re-ran {script}" in last, r.stderr
    assert 'if __name__ == "__main__":' in last and "arm.stream_process = false" in last, last
    assert len(versions) == 1, "the stream process connected to the controller while re-running the script"
    names = [c.name for c in fake.command_log()]
    assert names.count("MOTION_EN") == 2 and "SET_MODE" in names, names  # enabled once, then switched off again
    assert (fake.mode, fake.state, fake.enabled) == before == (0, 4, False)
