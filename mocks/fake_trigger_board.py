"""A simulated trigger/flash microcontroller on a real pseudo-terminal pair.

``FakeTriggerBoard`` opens ``os.openpty()``, serves the firmware protocol of the paper's trigger box on the
master side (see ``drivers/trigger_board.py`` for the table) and publishes the slave's tty path as
:attr:`port`: the real driver opens that path exactly as it opens ``/dev/ttyUSB0``. Every pulse (single
``t`` or continuous ``r`` at the set rate) calls the registered listeners with a :class:`TriggerPulse`
(sequence number and host timestamp): that is the "wire" to the fake cameras' trigger inputs.

Fault injection (:meth:`set_fault`): no reply, garbage bytes, slow replies, a wrong device, and
:meth:`unplug` (the pty master closes: the driver sees the device vanish). Firmware variants: every reply
after ``reply_delay_s`` (as a 9600-baud board behind a busy USB adapter answers ~20 ms late), unrelated
``chatter`` lines sent on every command before its reply, confirmations of ``f``/``c`` worded otherwise
(``reword``), and a board that clamps the rate to ``max_rate_hz`` (its confirmation says so).

Every line the fake sends is logged with its send time in :attr:`sent` (``(stamp_ns, line)``, host clock):
tests compare the driver's acknowledgement times with what the board really sent, and its pulse stamps with
:attr:`pulses`.
"""
from __future__ import annotations

import enum
import logging
import os
import select
import threading
import time
import tty
from collections.abc import Callable
from dataclasses import dataclass

log = logging.getLogger(__name__)


class BoardFault(enum.Enum):
    NONE = "none"
    NO_REPLY = "no_reply"          # reads commands, never answers, never fires
    GARBAGE = "garbage"            # answers with non-ASCII noise (as at a wrong baud rate)
    SLOW_REPLY = "slow_reply"      # answers after slow_reply_s
    WRONG_DEVICE = "wrong_device"  # some other serial gadget: readable, but not the protocol
    BANNER = "banner"              # prints a boot/info line before each reply (firmware variants do)
    TERSE = "terse"                # a firmware variant without the "Camera trigger delay" line after 'c'


@dataclass(frozen=True)
class TriggerPulse:
    """One pulse on the camera trigger lines: ``seq`` counts every pulse of this board (single and continuous,
    from 1); ``stamp_ns`` is the pulse time on the host clock; ``flash_duration_ms`` the flash length."""

    seq: int
    stamp_ns: int
    flash_duration_ms: int
    continuous: bool


GARBAGE_BYTES = b"\xfe\x81\x00\xff\x9cq\xe3\r\n"


class FakeTriggerBoard:
    """Microcontroller emulator (simulated hardware) serving the trigger box protocol on a pty."""

    def __init__(self, rate_hz: int = 1, flash_duration_ms: int = 200,
                 clock_ns: Callable[[], int] = time.time_ns, reply_delay_s: float = 0.0,
                 chatter: tuple[str, ...] = (), reword: dict[str, str] | None = None,
                 max_rate_hz: int = 20):
        """reply_delay_s: every reply is sent this long after its command (a pulse still fires on receipt).
        chatter: unrelated lines (debug output of some firmware) sent right away on every command.
        reword: per command letter 'f'/'c', the whole confirmation as a template with ``{v}`` for the value
            set, e.g. ``{"c": "rate ok: {v}"}`` or ``{"f": "done"}``, instead of the paper firmware's lines.
        max_rate_hz: rates above it are clamped (and the confirmation names the clamped rate)."""
        self.reply_delay_s = reply_delay_s
        self.chatter = tuple(chatter)
        self.reword = dict(reword or {})
        self.max_rate_hz = max_rate_hz
        self.sent: list[tuple[int, str]] = []
        self.rate_hz = rate_hz
        self.flash_duration_ms = flash_duration_ms
        self._clock_ns = clock_ns
        self._listeners: list[Callable[[TriggerPulse], None]] = []
        self._lock = threading.Lock()
        self._write_lock = threading.Lock()
        self._master: int | None = None
        self._slave: int | None = None
        self.port: str = ""
        self._stop = threading.Event()
        self._serve_thread: threading.Thread | None = None
        self._cont_thread: threading.Thread | None = None
        self._cont_stop = threading.Event()
        self._seq = 0
        self._fault = BoardFault.NONE
        self._fault_left: int | None = None
        self.slow_reply_s = 0.0
        self.commands: list[str] = []      # every line received, in order (protocol conformance checks)
        self.pulses: list[TriggerPulse] = []
        self.unplugged = False
        self._awaiting_value: str | None = None
        self._variant = BoardFault.NONE
        self._cont_lock = threading.Lock()  # guards starting/stopping the continuous-pulse thread

    # ---------------------------------------------------------------- lifecycle
    def start(self) -> "FakeTriggerBoard":
        master, slave = os.openpty()
        tty.setraw(slave)  # no echo, no line discipline: bytes pass as on a USB CDC/FTDI port
        self._master, self._slave = master, slave
        self.port = os.ttyname(slave)
        self._stop.clear()
        self._serve_thread = threading.Thread(target=self._serve, name="fake-trigger-board", daemon=True)
        self._serve_thread.start()
        return self

    def stop(self) -> None:
        """Stop pulsing and serving, and close both pty ends."""
        self._stop.set()
        self._stop_continuous()
        if self._serve_thread is not None:
            self._serve_thread.join(timeout=2.0)
            self._serve_thread = None
        for fd in (self._master, self._slave):
            if fd is not None:
                try:
                    os.close(fd)
                except OSError:
                    pass
        self._master = self._slave = None

    def __enter__(self) -> "FakeTriggerBoard":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def unplug(self) -> None:
        """Simulate pulling the USB cable: stop pulsing and close both pty ends (the driver's next read/write
        fails with EIO and the tty path disappears)."""
        self.unplugged = True
        self.stop()

    # ---------------------------------------------------------------- configuration / inspection
    def add_listener(self, fn: Callable[[TriggerPulse], None]) -> None:
        """Call ``fn(pulse)`` on every pulse (on the board's thread: keep it short)."""
        with self._lock:
            self._listeners.append(fn)

    def remove_listener(self, fn: Callable[[TriggerPulse], None]) -> None:
        with self._lock:
            self._listeners.remove(fn)

    def set_fault(self, fault: BoardFault, count: int | None = None, slow_reply_s: float = 1.5) -> None:
        """Misbehave as ``fault`` for the next ``count`` commands (None: until set back to NONE)."""
        with self._lock:
            self._fault = fault
            self._fault_left = count
            self.slow_reply_s = slow_reply_s

    @property
    def continuous(self) -> bool:
        return self._cont_thread is not None and self._cont_thread.is_alive()

    @property
    def pulse_count(self) -> int:
        return self._seq

    # ---------------------------------------------------------------- internals
    def _take_fault(self) -> BoardFault:
        with self._lock:
            f = self._fault
            if f is not BoardFault.NONE and self._fault_left is not None:
                self._fault_left -= 1
                if self._fault_left <= 0:
                    self._fault, self._fault_left = BoardFault.NONE, None
            return f

    def _send(self, text: str | bytes, delay_s: float = 0.0) -> None:
        data = text if isinstance(text, bytes) else text.encode("ascii")
        if self._variant is BoardFault.BANNER:
            data = b"Trigger box firmware 1.0 (simulated)\r\n" + data

        def write() -> None:
            if delay_s:
                if self._stop.wait(delay_s):
                    return
            with self._write_lock:
                fd = self._master
                if fd is None:
                    return
                stamp = self._clock_ns()
                # Recorded before the write: the host may read the line and a test may look at `sent` before
                # this thread runs again (a preempted writer once left an ack sent but not yet listed).
                lines = [(stamp, line.rstrip(b"\r").decode("ascii", errors="replace"))
                         for line in data.split(b"\n") if line.strip()]
                self.sent.extend(lines)
                try:
                    os.write(fd, data)
                except OSError:
                    del self.sent[len(self.sent) - len(lines):]
                    return

        if delay_s:
            threading.Thread(target=write, daemon=True).start()
        else:
            write()

    def _pulse(self, continuous: bool) -> TriggerPulse:
        with self._lock:
            self._seq += 1
            pulse = TriggerPulse(self._seq, self._clock_ns(), self.flash_duration_ms, continuous)
            self.pulses.append(pulse)
            listeners = list(self._listeners)
        for fn in listeners:
            try:
                fn(pulse)
            except Exception:  # noqa: BLE001 - a broken listener must not stop the firmware
                log.exception("fake trigger board: listener failed")
        return pulse

    def _continuous_loop(self) -> None:
        period = 1.0 / self.rate_hz
        t_next = time.monotonic()
        while not self._cont_stop.is_set():
            self._pulse(continuous=True)
            t_next += period
            delay = t_next - time.monotonic()
            if delay < 0:  # fell behind (slow listener): skip missed slots instead of bursting
                t_next = time.monotonic()
                delay = 0
            if self._cont_stop.wait(delay):
                break

    def _start_continuous(self) -> None:
        # Under the lock: an unplug() on another thread must never see a thread assigned but not started.
        with self._cont_lock:
            if self.continuous or self._stop.is_set():
                return
            self._cont_stop.clear()
            self._cont_thread = threading.Thread(target=self._continuous_loop, name="fake-board-continuous",
                                                 daemon=True)
            self._cont_thread.start()

    def _stop_continuous(self) -> None:
        self._cont_stop.set()
        with self._cont_lock:
            t, self._cont_thread = self._cont_thread, None
        if t is not None and t is not threading.current_thread():
            t.join(timeout=2.0)

    def _serve(self) -> None:
        buf = b""
        while not self._stop.is_set():
            fd = self._master
            if fd is None:
                return
            try:
                r, _, _ = select.select([fd], [], [], 0.05)
            except (OSError, ValueError):
                return
            if not r:
                continue
            try:
                data = os.read(fd, 1024)
            except OSError:
                # EIO: no process holds the slave open right now (the driver closed it); keep serving.
                time.sleep(0.01)
                continue
            if not data:
                continue
            buf += data
            while b"\n" in buf:
                raw, buf = buf.split(b"\n", 1)
                line = raw.strip(b"\r").decode("ascii", errors="replace").strip()
                if line:
                    self._handle(line)

    def acks_sent(self) -> list[int]:
        """Send times (host ns) of every "Single trigger" line the board sent, in order."""
        return [t for t, line in self.sent if line == "Single trigger"]

    def _handle(self, line: str) -> None:
        self.commands.append(line)
        fault = self._take_fault()
        if fault is BoardFault.NO_REPLY:
            return
        for text in self.chatter:
            self._send(text + "\r\n")
        if fault is BoardFault.GARBAGE:
            self._send(GARBAGE_BYTES)
            return
        if fault is BoardFault.WRONG_DEVICE:
            self._send("Grbl 1.1h ['$' for help]\r\n" if line == "i" else "ok\r\n")
            return
        delay = self.slow_reply_s if fault is BoardFault.SLOW_REPLY else self.reply_delay_s
        self._variant = fault if fault in (BoardFault.BANNER, BoardFault.TERSE) else BoardFault.NONE

        if self._awaiting_value is not None:
            cmd, self._awaiting_value = self._awaiting_value, None
            self._set_value(cmd, line, delay)
            return
        cmd, rest = line[0], line[1:].strip()
        if cmd in "fc":
            if rest:  # "f100" on one line is accepted too (Serial.parseInt reads across it)
                self._set_value(cmd, rest, delay)
            else:
                self._awaiting_value = cmd
            return
        if line == "i":
            self._send("ih\r\n", delay)
        elif line == "t":
            self._pulse(continuous=False)
            self._send("Single trigger\r\n", delay)
        elif line == "r":
            self._start_continuous()
        elif line == "s":
            self._stop_continuous()
        else:
            self._send(f"ERROR: unknown command {line!r}\r\n", delay)

    def _set_value(self, cmd: str, text: str, delay: float) -> None:
        try:
            v = int(text)
        except ValueError:
            self._send(f"ERROR: not a number: {text!r}\r\n", delay)
            return
        if cmd == "f":
            if not 0 <= v <= 300:
                self._send("ERROR: flash duration must be 0-300 ms\r\n", delay)
                return
            self.flash_duration_ms = v
            if "f" in self.reword:
                self._send(self.reword["f"].format(v=v) + "\r\n", delay)
                return
            self._send(f"I got...\r\n{v}\r\nFlash duration set to {v} milliseconds\r\n", delay)
        else:
            if not 1 <= v <= 20:
                self._send("ERROR: frequency must be 1-20 Hz\r\n", delay)
                return
            got, v = v, min(v, self.max_rate_hz)
            self.rate_hz = v
            if "c" in self.reword:
                self._send(self.reword["c"].format(v=v) + "\r\n", delay)
                return
            tail = ("" if self._variant is BoardFault.TERSE
                    else f"Camera trigger delay set to {1000.0 / v:.2f} milliseconds\r\n")
            self._send(f"I got...\r\n{got}\r\nFlash frequency set to {v}Hz\r\n" + tail, delay)
