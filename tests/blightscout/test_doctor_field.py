"""`blightscout doctor` and a short `inspect` on the FIELD path (field defaults, the real xArm driver + SDK)
against the fake controller, with an older and a 1305-series arm; doctor's FAIL cases with their fixes."""
from __future__ import annotations

import re

import pytest

from blightscout.cli import main
from mocks.fake_trigger_board import FakeTriggerBoard
from mocks.fake_xarm_controller import NEW_SERIES_SN, OLD_SERIES_SN, FakeControllerBindError, FakeXArmConfig, \
    FakeXArmController

pytestmark = pytest.mark.root
SERIES = pytest.mark.parametrize("serial", [OLD_SERIES_SN, NEW_SERIES_SN], ids=["sn1200", "sn1305"])


@pytest.fixture
def controller(request):
    started = []

    def start(**cfg) -> FakeXArmController:
        try:
            fake = FakeXArmController.on_free_loopback(config=FakeXArmConfig(**cfg))
        except FakeControllerBindError as e:
            pytest.skip(f"fake xArm controller needs ports 502/30001-30003 on 127.0.0.N: {e}")
        started.append(fake)
        return fake

    yield start
    for fake in started:
        fake.stop()


#: The fake controller is a thread of the test process, which here also runs the whole inspect run, on a
#: machine that may be loaded by other jobs: at load ~35 on 2 cores it answered servo calls in 28-57 ms on
#: average (the period is 10 ms), and the field's max_stream_lag_s (1 s) ended the move as "the controller
#: answers too slowly" -- right for a real box, which answers within the period. The run's stream bounds
#: are widened for this simulated controller only; the policies themselves are tested in
#: tests/drivers/test_xarm_driver.py, the field defaults in tests/drivers/test_xarm_stream_process.py.
SIMULATED_CONTROLLER_BOUNDS = "max_stream_lag_s = 60.0\ncall_timeout_s = 5.0\nwatchdog_cycles = 300\n"


def field_file(tmp_path, host: str, extra: str = "") -> str:
    """A field setup: the real xArm driver at `host`; trigger board and cameras simulated (no hardware here)."""
    f = tmp_path / "field.toml"
    f.write_text(f'base = "field"\n\n[drivers]\narm = "xarm"\ntrigger = "fake"\ncameras = "sim"\n\n'
                 f'[arm]\nip = "{host}"\nmode_switch_timeout_s = 0.6\n{SIMULATED_CONTROLLER_BOUNDS}\n'
                 f'[trigger]\nopen_settle_s = 0.0\n\n'
                 f'[sim]\nwidth = 160\nheight = 120\n\n[workspace]\nn_samples = 20000\n{extra}')
    return str(f)


def _line(out: str, check: str) -> str:
    m = re.search(rf"^\s+\[(\w+)\s*\] {re.escape(check)}\s+(.*)$", out, re.M)
    assert m, out
    return f"{m.group(1)} {m.group(2)}"


@SERIES
def test_doctor_on_the_field_path_reports_the_arm_and_its_limit_table(tmp_path, capsys, monkeypatch, controller,
                                                                      serial):
    monkeypatch.setenv("BLIGHTSCOUT_CACHE_DIR", str(tmp_path / "cache"))
    fake = controller(serial_number=serial)
    rc = main(["doctor", "--config", field_file(tmp_path, fake.host), "--enable"])
    out = capsys.readouterr().out
    arm = _line(out, "arm")
    table = "xarm6-sn1305 (J2 <= 2.0246" if serial == NEW_SERIES_SN else "xarm6-type6 (J2 <= 2.0944"
    assert arm.startswith("OK ") and f"SN {serial}" in arm and "firmware 2.5.0" in arm and table in arm, arm
    assert "mode 1 (servo)" in arm and "then put back (mode 0, state 4, motors off)" in arm, arm
    assert (fake.mode, fake.state, fake.enabled) == (0, 4, False)  # as it was at power-up
    trig = _line(out, "trigger board")
    assert trig.startswith("OK ") and "'ih'" in trig and "rate 1 Hz (confirmed" in trig and "flash 200 ms" in trig
    assert rc == 0, out


@pytest.mark.parametrize("setup, needle", [
    ({"inject": 22}, r"controller error C22 Self-collision error; fix:"),
    ({"inject": 2}, r"controller error C2 .*; fix: release the emergency stop"),
    ({"stuck_stopped": True}, r"stays stopped \(state 4\).*; fix: release the emergency stop"),
    ({"locked_mode": 0}, r"in mode 0, the run uses mode 1 \(servo\).*; fix: .*close UFACTORY Studio"),
], ids=["latched-error", "estop-io", "state-4", "wrong-mode"])
def test_doctor_fails_a_controller_the_run_could_not_use(tmp_path, capsys, monkeypatch, controller, setup, needle):
    monkeypatch.setenv("BLIGHTSCOUT_CACHE_DIR", str(tmp_path / "cache"))
    inject = setup.pop("inject", None)
    fake = controller(serial_number=NEW_SERIES_SN, **setup)
    if inject:
        fake.inject_error(inject)
    rc = main(["doctor", "--config", field_file(tmp_path, fake.host), "--enable"])
    out = capsys.readouterr().out
    arm = _line(out, "arm")
    assert arm.startswith("FAIL ") and re.search(needle, arm), arm
    assert f"SN {NEW_SERIES_SN}" in arm  # the identity is printed even when the check fails
    assert rc == 1 and "fix: arm" in out.splitlines()[-1]


#: the commands that only read: all doctor may send without --enable
READS = {"GET_VERSION", "GET_ROBOT_SN", "GET_STATE", "GET_CMDNUM", "GET_ERROR", "GET_TCP_POSE", "GET_JOINT_POS"}


@pytest.mark.parametrize("mode,state,enabled", [(m, s, True) for m in (0, 1, 6) for s in (2, 4)]
                         + [(0, 4, False), (1, 4, False)])
def test_doctor_is_read_only_against_a_controller_it_did_not_start(tmp_path, capsys, monkeypatch, controller,
                                                                   mode, state, enabled):
    """Whatever mode/state/motors the controller is in, doctor (without --enable) reports them and leaves them:
    only reads reach it; OK only for an arm already in the run's mode (servo), ready and enabled."""
    monkeypatch.setenv("BLIGHTSCOUT_CACHE_DIR", str(tmp_path / "cache"))
    fake = controller()
    fake.set_controller_state(mode, state, enabled)
    fake.inject_warning(11)
    fake.clear_logs()
    rc = main(["doctor", "--config", field_file(tmp_path, fake.host)])
    arm = _line(capsys.readouterr().out, "arm")
    sent = {c.name for c in fake.command_log()}
    assert sent <= READS, f"doctor sent {sorted(sent - READS)} without --enable"
    assert (fake.mode, fake.state, fake.enabled, fake.warn_code) == (mode, state, enabled, 11)
    words = f"mode {mode}" + (" (servo)" if mode == 1 else " (online trajectory)" if mode == 6 else "")
    assert f"{words}, state {state}" in arm and ("motors on" if enabled else "motors off") in arm, arm
    if (mode, state, enabled) == (1, 2, True):
        assert arm.startswith("OK "), arm
    else:
        assert arm.startswith("WARN ") and "read-only: not changed" in arm and "doctor --enable" in arm, arm
    assert rc == 0


def test_doctor_enable_puts_a_stopped_enabled_arm_back(tmp_path, capsys, monkeypatch, controller):
    monkeypatch.setenv("BLIGHTSCOUT_CACHE_DIR", str(tmp_path / "cache"))
    fake = controller()
    fake.set_controller_state(6, 4, True)
    rc = main(["doctor", "--config", field_file(tmp_path, fake.host), "--enable"])
    arm = _line(capsys.readouterr().out, "arm")
    assert rc == 0 and arm.startswith("OK ") and "put back (mode 6, state 4, motors on)" in arm, arm
    assert "MOTION_EN" in {c.name for c in fake.command_log()}
    assert (fake.mode, fake.state, fake.enabled) == (6, 4, True)


def test_doctor_gives_up_on_a_silent_controller_at_the_deadline(tmp_path, capsys, monkeypatch, controller):
    monkeypatch.setenv("BLIGHTSCOUT_CACHE_DIR", str(tmp_path / "cache"))
    fake = controller()
    fake.hang(None)
    rc = main(["doctor", "--config", field_file(tmp_path, fake.host), "--set", "arm.connect_timeout_s=1.0"])
    arm = _line(capsys.readouterr().out, "arm")
    assert rc == 1 and arm.startswith("FAIL ") and "no answer within 1 s" in arm


def test_doctor_warns_when_the_board_does_not_confirm_its_settings(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("BLIGHTSCOUT_CACHE_DIR", str(tmp_path / "cache"))
    f = tmp_path / "board.toml"
    with FakeTriggerBoard(reword={"f": "done", "c": "OK"}) as board:
        f.write_text(f'[drivers]\narm = "simulated"\ntrigger = "serial"\ncameras = "sim"\n'
                     f'[trigger]\nport = "{board.port}"\nopen_settle_s = 0.0\ntimeout_s = 0.3\n')
        main(["doctor", "--config", str(f)])
    trig = _line(capsys.readouterr().out, "trigger board")
    assert trig.startswith("WARN ") and "UNCONFIRMED" in trig and "'ih'" in trig


@pytest.fixture(scope="module")
def inspect_cache(tmp_path_factory):
    """One BLIGHTSCOUT_CACHE_DIR for both series' short inspect: the first builds the reachability map (20000
    samples), the second reads it (the map's cache is keyed by its parameters and is not what is tested here)."""
    return tmp_path_factory.mktemp("field_inspect_cache")


@pytest.mark.slow
@SERIES
def test_short_inspect_on_the_field_path(tmp_path, capsys, monkeypatch, controller, serial, inspect_cache):
    from tests.conftest import free_port

    monkeypatch.setenv("BLIGHTSCOUT_CACHE_DIR", str(inspect_cache))
    fake = controller(serial_number=serial)
    cfg = field_file(tmp_path, fake.host, extra=f'\n[bus]\nhub = "tcp/127.0.0.1:{free_port()}"\n')
    rc = main(["inspect", "--config", cfg, "--views", "2", "--out", str(tmp_path / "runs"), "--speed-scale", "1.0"])
    out, err = capsys.readouterr()
    assert rc == 0, out + err
    (run_dir,) = (tmp_path / "runs").iterdir()
    import json

    st = json.loads((run_dir / "run.json").read_text())
    assert st["state"] == "completed", st
    assert len([c for c in fake.servo_log() if c.accepted]) > 10  # the arm really moved, through the SDK
    resolved = (run_dir / "config.toml").read_text()
    # the field defaults (the simulation's stream from a thread; the bounds above are this file's own)
    assert "stream_process = true" in resolved and "realtime_priority = 50" in resolved
    assert "watchdog_cycles = 300" in resolved and "max_stream_lag_s = 60.0" in resolved


@pytest.mark.parametrize("mode,state,motors,verdict", [
    (1, 2, True, "OK"), (1, 2, None, "OK"), (1, 1, True, "WARN"), (1, 3, True, "WARN"), (1, 4, True, "WARN"),
    (1, 2, False, "WARN"), (0, 2, True, "WARN"), (6, 2, True, "WARN")])
def test_the_read_only_verdict_of_each_mode_state_and_motors(mode, state, motors, verdict):
    """Every branch of the read-only verdict (servo run): OK only in servo mode, standby, motors not off; an arm
    moving under another program is named as such."""
    import numpy as np

    from blightscout.commands.doctor import arm_readonly_verdict
    from drivers.arm import ArmState
    from drivers.xarm_arm import XArmConfig

    st = ArmState(q=np.zeros(6), dq=np.zeros(6), mode=mode, state=state, error_code=0, warn_code=0, stamp_ns=1)
    status, text = arm_readonly_verdict(st, motors, None, XArmConfig(ip="192.0.2.1"), "arm")
    assert status == verdict, text
    assert f"state {state} (" in text and "no error" in text
    if state == 1:
        assert "another program drives it" in text
    elif verdict == "WARN":
        assert "read-only: not changed" in text and "doctor --enable" in text
    from dataclasses import replace

    status, text = arm_readonly_verdict(replace(st, error_code=31), motors, None, XArmConfig(ip="192.0.2.1"), "arm")
    assert status == "FAIL" and "controller error" in text
