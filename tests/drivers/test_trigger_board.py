"""Protocol conformance of SerialTriggerBoard against the fake microcontroller on a real pty."""
from __future__ import annotations

import os
import threading
import time

import pytest

from drivers.trigger_board import (SerialTriggerBoard, TriggerBoard, TriggerBoardBusy, TriggerBoardConfig,
                                   TriggerBoardDisconnected, TriggerBoardError, TriggerBoardGarbage,
                                   TriggerBoardNoReply, TriggerBoardNotFound, TriggerBoardRefused,
                                   TriggerBoardWrongDevice)
from mocks.fake_trigger_board import BoardFault, FakeTriggerBoard

FAST = dict(timeout_s=0.3, open_settle_s=0.0, value_delay_s=0.01)


@pytest.fixture
def fake():
    with FakeTriggerBoard() as b:
        yield b


def _wait_for(cond, timeout_s=2.0):
    """The fake serves on its own thread: wait until it has processed what the driver wrote."""
    deadline = time.monotonic() + timeout_s
    while not cond() and time.monotonic() < deadline:
        time.sleep(0.005)
    return cond()


def _cfg(fake, **kw):
    return TriggerBoardConfig(port=fake.port, **{**FAST, **kw})


def test_connect_speaks_the_paper_protocol(fake):
    with SerialTriggerBoard(_cfg(fake, flash_duration_ms=150, rate_hz=5)) as board:
        assert isinstance(board, TriggerBoard)
        assert board.identity == "ih"
        ser = board._ser
        assert (ser.baudrate, ser.bytesize, ser.parity, ser.stopbits) == (9600, 8, "N", 1)
    # i, then f + value line, then c + value line, exactly as the paper's host code sends them.
    assert fake.commands == ["i", "f", "150", "c", "5"]
    assert fake.flash_duration_ms == 150 and fake.rate_hz == 5


def test_single_trigger_fires_once_and_counts(fake):
    seen = []
    fake.add_listener(seen.append)
    with SerialTriggerBoard(_cfg(fake)) as board:
        t0 = time.time_ns()
        ev1 = board.trigger()
        ev2 = board.trigger()
    assert [p.seq for p in seen] == [1, 2] and not seen[0].continuous
    assert (ev1.seq, ev2.seq) == (1, 2)
    assert t0 <= ev1.stamp_ns <= ev1.acked_ns <= ev2.stamp_ns
    # The host's pulse estimate brackets the board's own pulse time (write .. reply).
    assert ev1.stamp_ns - 5_000_000 <= seen[0].stamp_ns <= ev1.acked_ns
    assert fake.commands[-2:] == ["t", "t"]


def test_continuous_pulses_at_rate_and_stops(fake):
    seen = []
    fake.add_listener(seen.append)
    with SerialTriggerBoard(_cfg(fake, rate_hz=20)) as board:
        board.start_continuous()
        assert board.continuous
        deadline = time.monotonic() + 3.0
        while len(seen) < 4 and time.monotonic() < deadline:
            time.sleep(0.01)
        with pytest.raises(TriggerBoardError, match="stop_continuous"):
            board.trigger()
        board.stop_continuous()
        assert _wait_for(lambda: not fake.continuous)
        n = len(seen)
        time.sleep(0.15)
        assert len(seen) == n, "pulses after stop"
    assert n >= 4 and all(p.continuous for p in seen)
    assert [p.seq for p in seen] == list(range(1, n + 1))
    assert "r" in fake.commands and "s" in fake.commands


def test_rate_change_while_continuous_stops_and_restarts(fake):
    with SerialTriggerBoard(_cfg(fake)) as board:
        board.start_continuous()
        board.set_rate_hz(10)
        assert board.continuous and board.rate_hz == 10
    assert _wait_for(lambda: fake.commands[-1:] == ["s"] and len(fake.commands) >= 10)
    i = fake.commands.index("r")
    assert fake.commands[i:i + 5] == ["r", "s", "c", "10", "r"]
    assert fake.commands[-1] == "s"  # disconnect stops continuous triggering
    assert _wait_for(lambda: not fake.continuous)


def test_value_ranges_checked_before_sending(fake):
    with SerialTriggerBoard(_cfg(fake)) as board:
        n = len(fake.commands)
        with pytest.raises(ValueError, match=r"flash_duration_ms: must be an integer in \[0, 300\]"):
            board.set_flash_duration_ms(301)
        with pytest.raises(ValueError, match=r"rate_hz: must be an integer in \[1, 20\]"):
            board.set_rate_hz(0)
        assert len(fake.commands) == n
        board.set_flash_duration_ms(0)
        board.set_flash_duration_ms(300)
        board.set_rate_hz(20)
    with pytest.raises(ValueError, match="rate_hz"):
        TriggerBoardConfig(rate_hz=21)


def test_board_error_line_is_refusal(fake):
    with SerialTriggerBoard(_cfg(fake)) as board:
        with pytest.raises(TriggerBoardRefused, match="ERROR"):
            board._exchange("x", None, lambda line: True, retries=0, expect="anything")


def test_no_device():
    with pytest.raises(TriggerBoardNotFound, match="/dev/ttyNOPE0"):
        SerialTriggerBoard(TriggerBoardConfig(port="/dev/ttyNOPE0", **FAST)).connect()


def test_not_a_tty(tmp_path):
    p = tmp_path / "plainfile"
    p.write_text("")
    with pytest.raises(TriggerBoardNotFound, match=str(p)):
        SerialTriggerBoard(TriggerBoardConfig(port=str(p), **FAST)).connect()


def test_exclusive_open(fake):
    with SerialTriggerBoard(_cfg(fake)):
        with pytest.raises(TriggerBoardBusy, match="in use"):
            SerialTriggerBoard(_cfg(fake)).connect()


def test_wrong_device(fake):
    fake.set_fault(BoardFault.WRONG_DEVICE)
    with pytest.raises(TriggerBoardWrongDevice, match="Grbl"):
        SerialTriggerBoard(_cfg(fake)).connect()


def test_garbage_is_retried_then_reported(fake):
    fake.set_fault(BoardFault.GARBAGE, count=1)
    with SerialTriggerBoard(_cfg(fake, retries=1)) as board:  # one garbage reply, then fine
        assert board.identity == "ih"
    assert fake.commands[:2] == ["i", "i"]
    fake.set_fault(BoardFault.GARBAGE)
    with pytest.raises(TriggerBoardGarbage, match="non-ASCII"):
        SerialTriggerBoard(_cfg(fake, retries=1)).connect()


def test_no_reply(fake):
    fake.set_fault(BoardFault.NO_REPLY)
    with pytest.raises(TriggerBoardNoReply, match="no reply to 'i'"):
        SerialTriggerBoard(_cfg(fake, retries=1)).connect()
    assert fake.commands == ["i", "i"]  # retried once


def test_trigger_is_never_retried(fake):
    with SerialTriggerBoard(_cfg(fake)) as board:
        fake.set_fault(BoardFault.NO_REPLY)
        with pytest.raises(TriggerBoardNoReply):
            board.trigger()
        assert fake.commands.count("t") == 1
        assert board.trigger_count == 0


def test_slow_reply_within_and_beyond_timeout(fake):
    with SerialTriggerBoard(_cfg(fake, timeout_s=0.5)) as board:
        fake.set_fault(BoardFault.SLOW_REPLY, count=1, slow_reply_s=0.2)
        assert board.identify() == "ih"
        fake.set_fault(BoardFault.SLOW_REPLY, count=1, slow_reply_s=0.7)
        assert board.identify() == "ih"  # first attempt times out, the late 'ih' is flushed, retry succeeds
        time.sleep(0.4)
        assert board.trigger().seq == 1  # no stale line confuses the next exchange


def test_unplugged_while_connected(fake):
    board = SerialTriggerBoard(_cfg(fake))
    board.connect()
    fake.unplug()
    with pytest.raises(TriggerBoardDisconnected, match="device gone"):
        board.trigger()
    assert not board.connected
    with pytest.raises(TriggerBoardError, match="not connected"):
        board.trigger()
    board.disconnect()


def test_concurrent_commands_are_serialized(fake):
    with SerialTriggerBoard(_cfg(fake)) as board:
        errors = []

        def work():
            try:
                for _ in range(5):
                    board.identify()
            except Exception as e:  # noqa: BLE001
                errors.append(e)

        ts = [threading.Thread(target=work) for _ in range(3)]
        for t in ts:
            t.start()
        for t in ts:
            t.join()
        assert not errors
        assert board.trigger().seq == 1


def test_port_path_is_a_real_tty(fake):
    fd = os.open(fake.port, os.O_RDWR | os.O_NOCTTY)
    try:
        assert os.isatty(fd)
    finally:
        os.close(fd)


def test_lines_before_the_reply_are_tolerated(fake):
    fake.set_fault(BoardFault.BANNER)
    with SerialTriggerBoard(_cfg(fake)) as board:  # i, f, c all answered after a banner line
        assert board.trigger().seq == 1


def test_rate_reply_without_delay_line_is_accepted(fake):
    with SerialTriggerBoard(_cfg(fake)) as board:
        fake.set_fault(BoardFault.TERSE)
        board.set_rate_hz(7)  # waits for the (missing) last line until the timeout, then accepts
        assert board.rate_hz == 7 and fake.rate_hz == 7


# ---------------------------------------------------------------- slow boards, chatter, acks matched to requests
def test_unrelated_lines_are_not_acks_and_the_pulse_is_stamped_at_the_write():
    """A board that answers 250 ms late and prints other lines at once: only its own "Single trigger"
    acknowledges, and the pulse stamp is the write (when the board fired), not the ack."""
    with FakeTriggerBoard(reply_delay_s=0.25, chatter=("dbg: vbat 11.9V", "Single trigger armed")) as fake:
        with SerialTriggerBoard(_cfg(fake, timeout_s=1.0)) as board:
            for k in range(3):
                ev = board.trigger()
                pulse = fake.pulses[-1]
                ack_sent = fake.acks_sent()[-1]
                assert ev.seq == k + 1 and len(fake.pulses) == k + 1
                assert ev.acked_ns >= ack_sent  # the real ack, not the chatter sent 250 ms earlier
                assert ev.stamp_ns <= pulse.stamp_ns + 3_000_000  # stamped at the write (+2 bytes at 9600 baud)
                assert pulse.stamp_ns - ev.stamp_ns < 200_000_000  # ... and not long before the board fired
                assert ev.acked_ns - ev.stamp_ns >= 200_000_000  # while the ack came a whole delay later


def test_a_late_ack_is_never_taken_as_the_next_triggers_ack():
    """The first trigger's reply comes after the timeout; the second trigger must not take it as its own."""
    with FakeTriggerBoard(reply_delay_s=0.15) as fake:
        with SerialTriggerBoard(_cfg(fake, timeout_s=0.3)) as board:
            fake.set_fault(BoardFault.SLOW_REPLY, count=1, slow_reply_s=0.5)
            with pytest.raises(TriggerBoardNoReply, match="Single trigger"):
                board.trigger()
            ev = board.trigger()  # sent at ~0.3 s: the first reply (0.5 s) would land inside its window
            assert len(fake.pulses) == 2 and fake.commands.count("t") == 2  # one pulse per request
            acks = fake.acks_sent()
            assert len(acks) == 2 and ev.acked_ns >= acks[1]  # its own ack, not the late first one
            assert abs(ev.stamp_ns - fake.pulses[1].stamp_ns) < 100_000_000
            assert board.trigger().seq == 2 and len(fake.pulses) == 3  # and the board goes on normally


def test_error_words_inside_other_lines_are_not_refusals():
    with FakeTriggerBoard(chatter=("status: no error",)) as fake:
        with SerialTriggerBoard(_cfg(fake)) as board:
            assert board.trigger().seq == 1


# ---------------------------------------------------------------- confirmations after identification
def test_reworded_confirmations_do_not_fail_connect_and_say_unconfirmed():
    with FakeTriggerBoard(reword={"f": "done", "c": "OK"}) as fake:
        with SerialTriggerBoard(_cfg(fake, flash_duration_ms=120, rate_hz=4)) as board:
            assert board.identity == "ih"
            assert (board.flash_duration_ms, board.rate_hz) == (120, 4) == (fake.flash_duration_ms, fake.rate_hz)
            assert board.settings_confirmed == {"rate_hz": False, "flash_duration_ms": False}
            text = board.describe_settings()
            assert "UNCONFIRMED" in text and "'done'" in text and "'OK'" in text
            assert board.trigger().seq == 1


def test_the_host_keeps_the_value_the_board_reports():
    # a board that clamps the rate to 10 Hz and says so: the host's rate is the device's
    with FakeTriggerBoard(max_rate_hz=10, reword={"f": "{v}"}) as fake:
        with SerialTriggerBoard(_cfg(fake, rate_hz=15, flash_duration_ms=80)) as board:
            assert board.rate_hz == 10 == fake.rate_hz and board.settings_confirmed["rate_hz"]
            assert board.flash_duration_ms == 80 and board.settings_confirmed["flash_duration_ms"]  # echoed
            assert "rate 10 Hz (confirmed" in board.describe_settings()


def test_no_confirmation_at_all_after_ih_is_not_fatal(fake):
    with SerialTriggerBoard(_cfg(fake)) as board:
        fake.set_fault(BoardFault.NO_REPLY, count=6)  # f and its value line, retried: never answered
        board.set_flash_duration_ms(90)
        assert board.flash_duration_ms == 90 and not board.settings_confirmed["flash_duration_ms"]
        assert "no reply" in board.describe_settings()


# ---------------------------------------------------------------- every OS-level error is a disconnect
@pytest.mark.parametrize("action", ["trigger", "set_rate_hz", "start_continuous"])
def test_device_vanishing_while_a_write_drains_is_a_disconnect(fake, action):
    """The device goes away between write() and tcdrain(): termios.error from the real tcdrain must come out
    as TriggerBoardDisconnected, with the board marked gone."""
    board = SerialTriggerBoard(_cfg(fake))
    board.connect()
    real_write = board._ser.write

    def write_then_vanish(data):
        n = real_write(data)
        fake.unplug()
        return n

    board._ser.write = write_then_vanish
    call = {"trigger": board.trigger, "set_rate_hz": lambda: board.set_rate_hz(3),
            "start_continuous": board.start_continuous}[action]
    with pytest.raises(TriggerBoardDisconnected, match="device gone"):
        call()
    assert not board.connected and not board.continuous
    board.disconnect()


def test_a_descriptor_closed_under_the_driver_is_a_disconnect(fake):
    board = SerialTriggerBoard(_cfg(fake))
    board.connect()
    os.close(board._ser.fd)
    with pytest.raises(TriggerBoardDisconnected):
        board.trigger()
    assert not board.connected
    board.disconnect()


def test_a_late_ack_inside_another_reply_is_accounted_for():
    """The late ack of a timed-out trigger arrives during a rate change: it is not part of that reply, and the
    next trigger does not wait for it again."""
    with FakeTriggerBoard(reword={"c": "rate {v}"}) as fake:  # no end line: 'c' waits its whole window
        with SerialTriggerBoard(_cfg(fake, timeout_s=0.4, late_reply_s=3.0)) as board:
            fake.set_fault(BoardFault.SLOW_REPLY, count=1, slow_reply_s=0.6)
            with pytest.raises(TriggerBoardNoReply):
                board.trigger()
            board.set_rate_hz(4)  # its reply window (0.4 .. 0.8 s) sees the late ack at 0.6 s
            assert board.rate_hz == 4 and "Single trigger" not in board.describe_settings()
            t0 = time.monotonic()
            assert board.trigger().seq == 1
            assert time.monotonic() - t0 < 1.5  # not the 3 s late_reply_s wait
