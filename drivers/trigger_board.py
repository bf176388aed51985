"""The flash/trigger microcontroller of the stereo camera, over a USB serial line.

Wire protocol of the paper's trigger box (``multi_camera_rig_trigger/hardware_interface.py``; UPSTREAM.md
§6.5): 9600 baud 8N1, ASCII lines terminated by ``\\n``, replies terminated by ``\\r\\n``:

=========================  ===============================================================================
host sends                 board replies
=========================  ===============================================================================
``i``                      ``ih`` (identification)
``t``                      one trigger pulse on both cameras' Line3 with the flash, then ``Single trigger``
``r``                      starts pulsing continuously at the set rate (no reply)
``s``                      stops continuous pulsing (no reply)
``f`` then ``<ms>``        flash duration 0-300 ms; replies with a line ``Flash duration set to ...``
``c`` then ``<Hz>``        rate 1-20 Hz; replies ``I got...``, ``<Hz>``, ``Flash frequency set to <Hz>Hz``,
                           ``Camera trigger delay set to <1000/Hz> milliseconds``
=========================  ===============================================================================

The value of ``f``/``c`` travels as its own line ~50 ms after the command letter, as the paper's working
host code does; a line containing ``ERROR`` is a refusal. The board reports nothing per continuous pulse, so
continuous captures are timed by the cameras' own timestamps.

Errors are :class:`TriggerBoardError` subclasses that say what happened on which port: no device, port busy,
wrong device, garbage, no reply, device unplugged, or a refused command.
"""
from __future__ import annotations

import errno
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

FLASH_MS_RANGE = (0, 300)
RATE_HZ_RANGE = (1, 20)


class TriggerBoardError(RuntimeError):
    """Base class of every trigger board failure; the message names the port."""


class TriggerBoardNotFound(TriggerBoardError):
    """No device at the configured port (missing path, permission, not a serial device)."""


class TriggerBoardBusy(TriggerBoardError):
    """Another process holds the port (exclusive open failed)."""


class TriggerBoardWrongDevice(TriggerBoardError):
    """A device answered, readably, but not as the trigger board (``i`` did not give ``ih``)."""


class TriggerBoardGarbage(TriggerBoardError):
    """The reply was not ASCII text of the protocol (wrong baud rate, line noise)."""


class TriggerBoardNoReply(TriggerBoardError):
    """The board did not answer within the timeout (after the configured retries)."""


class TriggerBoardDisconnected(TriggerBoardError):
    """The device went away while in use (USB unplugged)."""


class TriggerBoardRefused(TriggerBoardError):
    """The board answered a command with an ERROR line."""


@dataclass(frozen=True)
class TriggerEvent:
    """One commanded trigger pulse: ``seq`` counts single triggers sent by this host (from 1);
    ``stamp_ns`` is the estimated pulse time on the host clock (time.time_ns): write time plus the
    transmission time of the command bytes; ``acked_ns`` is when the board's reply line arrived."""

    seq: int
    stamp_ns: int
    acked_ns: int


@runtime_checkable
class TriggerBoard(Protocol):
    """A device that fires the two cameras and the flash together."""

    def connect(self) -> None: ...
    def disconnect(self) -> None: ...
    def __enter__(self) -> "TriggerBoard": ...
    def __exit__(self, *exc: object) -> None: ...
    def identify(self) -> str: ...
    def trigger(self) -> TriggerEvent: ...
    def start_continuous(self) -> None: ...
    def stop_continuous(self) -> None: ...
    def set_flash_duration_ms(self, ms: int) -> None: ...
    def set_rate_hz(self, hz: int) -> None: ...
    @property
    def rate_hz(self) -> int: ...
    @property
    def flash_duration_ms(self) -> int: ...
    @property
    def continuous(self) -> bool: ...


@dataclass
class TriggerBoardConfig:
    """Serial trigger board settings (TOML section ``[drivers.trigger_board]``).

    port: serial device path or pyserial URL (prefer ``/dev/serial/by-id/...`` on the robot).
    baudrate: line speed; the firmware uses 9600 (8N1).
    timeout_s: how long to wait for each reply line.
    write_timeout_s: how long a write may block.
    retries: extra attempts of an idempotent command (i, f, c) after no reply or garbage. A single trigger
        ``t`` is never retried: the pulse may have fired even when its reply was lost.
    flash_duration_ms: flash pulse length applied at connect (0-300; the paper's default 200).
    rate_hz: continuous trigger rate applied at connect (1-20; the paper's default 1).
    exclusive: lock the port (flock) so a second process cannot talk to the board at the same time.
    open_settle_s: pause after opening the port before the first command (boards that reset on open need ~2 s).
    value_delay_s: pause between a command letter and its value line (the firmware reads them separately).
    """

    port: str = "/dev/ttyUSB0"
    baudrate: int = 9600
    timeout_s: float = 1.0
    write_timeout_s: float = 1.0
    retries: int = 2
    flash_duration_ms: int = 200
    rate_hz: int = 1
    exclusive: bool = True
    open_settle_s: float = 0.05
    value_delay_s: float = 0.05

    def __post_init__(self) -> None:
        if not self.port:
            raise ValueError("port: must be a device path or pyserial URL, got ''")
        if self.baudrate <= 0:
            raise ValueError(f"baudrate: must be > 0, got {self.baudrate}")
        if not self.timeout_s > 0:
            raise ValueError(f"timeout_s: must be > 0, got {self.timeout_s}")
        if not self.write_timeout_s > 0:
            raise ValueError(f"write_timeout_s: must be > 0, got {self.write_timeout_s}")
        if self.retries < 0:
            raise ValueError(f"retries: must be >= 0, got {self.retries}")
        _check_flash(self.flash_duration_ms, "flash_duration_ms")
        _check_rate(self.rate_hz, "rate_hz")
        if self.open_settle_s < 0 or self.value_delay_s < 0:
            raise ValueError("open_settle_s, value_delay_s: must be >= 0")


def _check_flash(ms: int, name: str = "flash_duration_ms") -> int:
    if isinstance(ms, bool) or int(ms) != ms or not FLASH_MS_RANGE[0] <= ms <= FLASH_MS_RANGE[1]:
        raise ValueError(f"{name}: must be an integer in [0, 300] ms, got {ms!r}")
    return int(ms)


def _check_rate(hz: int, name: str = "rate_hz") -> int:
    if isinstance(hz, bool) or int(hz) != hz or not RATE_HZ_RANGE[0] <= hz <= RATE_HZ_RANGE[1]:
        raise ValueError(f"{name}: must be an integer in [1, 20] Hz, got {hz!r}")
    return int(hz)


class SerialTriggerBoard:
    """:class:`TriggerBoard` over pyserial. Thread-safe (one command exchange at a time)."""

    def __init__(self, config: TriggerBoardConfig | None = None, clock_ns: Callable[[], int] = time.time_ns):
        self.config = config or TriggerBoardConfig()
        self._clock_ns = clock_ns
        self._ser = None
        self._lock = threading.RLock()
        self._seq = 0
        self._continuous = False
        self._rate_hz = self.config.rate_hz
        self._flash_ms = self.config.flash_duration_ms
        self.identity: str | None = None

    # ---------------------------------------------------------------- lifecycle
    def connect(self) -> None:
        """Open the port (exclusive), check the board identifies as ``ih``, apply flash duration and rate."""
        import serial  # pyserial: imported here so the package imports without it

        with self._lock:
            if self._ser is not None:
                return
            cfg = self.config
            try:
                ser = serial.serial_for_url(cfg.port, do_not_open=True, baudrate=cfg.baudrate,
                                            bytesize=serial.EIGHTBITS, parity=serial.PARITY_NONE,
                                            stopbits=serial.STOPBITS_ONE, timeout=cfg.timeout_s,
                                            write_timeout=cfg.write_timeout_s, xonxoff=False, rtscts=False)
                if cfg.exclusive and hasattr(ser, "exclusive"):
                    ser.exclusive = True
                ser.open()
            except serial.SerialException as e:
                raise self._classify_open_error(e) from None
            except (OSError, ValueError) as e:
                raise TriggerBoardNotFound(f"trigger board at {cfg.port}: cannot open: {e}") from None
            self._ser = ser
            try:
                if cfg.open_settle_s:
                    time.sleep(cfg.open_settle_s)
                self.identity = self.identify()
                self.set_flash_duration_ms(self._flash_ms)
                self.set_rate_hz(self._rate_hz)
            except BaseException:
                self._close_port()
                raise

    def _classify_open_error(self, e: Exception) -> TriggerBoardError:
        port = self.config.port
        text = str(e)
        code = getattr(e, "errno", None)
        if "exclusively lock" in text or code in (errno.EAGAIN, errno.EWOULDBLOCK, errno.EBUSY):
            return TriggerBoardBusy(f"trigger board at {port}: port is in use by another process ({text})")
        return TriggerBoardNotFound(f"trigger board at {port}: no device ({text})")

    def disconnect(self) -> None:
        """Stop continuous triggering (best effort) and close the port."""
        with self._lock:
            if self._ser is None:
                return
            if self._continuous:
                try:
                    self._write_line("s")
                except TriggerBoardError:
                    pass
                self._continuous = False
            self._close_port()

    def _close_port(self) -> None:
        ser, self._ser = self._ser, None
        if ser is not None:
            try:
                ser.close()
            except Exception:  # noqa: BLE001 - the device may already be gone
                pass

    def __enter__(self) -> "SerialTriggerBoard":
        self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        self.disconnect()

    @property
    def connected(self) -> bool:
        return self._ser is not None

    @property
    def rate_hz(self) -> int:
        return self._rate_hz

    @property
    def flash_duration_ms(self) -> int:
        return self._flash_ms

    @property
    def continuous(self) -> bool:
        return self._continuous

    @property
    def trigger_count(self) -> int:
        """Single triggers sent since construction."""
        return self._seq

    # ---------------------------------------------------------------- low level
    def _need(self):
        if self._ser is None:
            raise TriggerBoardError(f"trigger board at {self.config.port}: not connected (call connect())")
        return self._ser

    def _write_line(self, text: str) -> int:
        """Write ``text\\n``; returns the host time just before the write."""
        import serial

        ser = self._need()
        t = self._clock_ns()
        try:
            ser.write((text + "\n").encode("ascii"))
            ser.flush()
        except serial.SerialTimeoutException:
            raise TriggerBoardNoReply(f"trigger board at {self.config.port}: write of {text!r} timed out") from None
        except (serial.SerialException, OSError) as e:
            self._mark_gone()
            raise TriggerBoardDisconnected(f"trigger board at {self.config.port}: device gone while writing "
                                           f"{text!r} ({e})") from None
        return t

    def _mark_gone(self) -> None:
        self._continuous = False
        self._close_port()

    def _read_line(self, deadline: float, cmd: str) -> str | None:
        """One reply line (without CR/LF) or None when ``deadline`` (monotonic s) passes."""
        import serial

        ser = self._need()
        buf = bytearray()
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                if buf:
                    raise TriggerBoardGarbage(f"trigger board at {self.config.port}: incomplete reply to {cmd!r}: "
                                              f"{bytes(buf)!r}")
                return None
            ser.timeout = min(remaining, self.config.timeout_s)
            try:
                chunk = ser.read_until(b"\n", 256)
            except (serial.SerialException, OSError) as e:
                self._mark_gone()
                raise TriggerBoardDisconnected(f"trigger board at {self.config.port}: device gone while waiting "
                                               f"for the reply to {cmd!r} ({e})") from None
            buf += chunk
            if buf.endswith(b"\n"):
                break
            if len(buf) >= 256:
                raise TriggerBoardGarbage(f"trigger board at {self.config.port}: reply to {cmd!r} has no line end: "
                                          f"{bytes(buf[:64])!r}...")
        raw = bytes(buf).rstrip(b"\r\n")
        try:
            line = raw.decode("ascii")
        except UnicodeDecodeError:
            raise TriggerBoardGarbage(f"trigger board at {self.config.port}: non-ASCII reply to {cmd!r}: "
                                      f"{raw[:64]!r}") from None
        if any(not (c.isprintable() or c == "\t") for c in line):
            raise TriggerBoardGarbage(f"trigger board at {self.config.port}: unprintable reply to {cmd!r}: {raw[:64]!r}")
        return line

    def _exchange(self, cmd: str, value: int | None, done: Callable[[str], bool], retries: int, expect: str,
                  partial_ok: Callable[[list[str]], bool] | None = None) -> tuple[list[str], int]:
        """Send ``cmd`` (and its value line) and read reply lines until ``done(line)``; returns (lines, write_ns).

        Lines before the expected one are kept (a board may print a banner or an echo first). No reply or
        garbage is retried up to ``retries`` times; readable lines that never include the expected one raise
        TriggerBoardWrongDevice (unless ``partial_ok(lines)``); an ERROR line raises TriggerBoardRefused."""
        ser = self._need()
        last: TriggerBoardError | None = None
        shown = cmd if value is None else f"{cmd} {value}"
        for _attempt in range(retries + 1):
            try:
                ser.reset_input_buffer()  # drop late replies of an earlier timed-out exchange
            except Exception as e:  # noqa: BLE001
                self._mark_gone()
                raise TriggerBoardDisconnected(f"trigger board at {self.config.port}: device gone ({e})") from None
            t_write = self._write_line(cmd)
            if value is not None:
                time.sleep(self.config.value_delay_s)
                self._write_line(str(int(value)))
            deadline = time.monotonic() + self.config.timeout_s
            lines: list[str] = []
            try:
                while True:
                    line = self._read_line(deadline, cmd)
                    if line is None:
                        if not lines:
                            raise TriggerBoardNoReply(f"trigger board at {self.config.port}: no reply to {shown!r} "
                                                      f"within {self.config.timeout_s:.2f} s")
                        if partial_ok is not None and partial_ok(lines):
                            return lines, t_write
                        raise TriggerBoardWrongDevice(f"trigger board at {self.config.port}: {shown!r} answered "
                                                      f"{lines!r}, expected {expect}: is this the trigger board?")
                    lines.append(line)
                    if "ERROR" in line.upper():
                        raise TriggerBoardRefused(f"trigger board at {self.config.port}: {shown!r} refused: {line!r}")
                    if done(line):
                        return lines, t_write
            except (TriggerBoardNoReply, TriggerBoardGarbage) as e:
                last = e
                continue
        assert last is not None
        raise last

    # ---------------------------------------------------------------- protocol
    def identify(self) -> str:
        """Send ``i``; the trigger board answers ``ih``. Raises TriggerBoardWrongDevice for other readable
        answers, TriggerBoardGarbage / TriggerBoardNoReply otherwise."""
        with self._lock:
            self._exchange("i", None, lambda line: line.strip() == "ih", self.config.retries, "'ih'")
            return "ih"

    def trigger(self) -> TriggerEvent:
        """Fire one pulse (cameras + flash) with ``t`` and wait for ``Single trigger``. Not retried."""
        with self._lock:
            if self._continuous:
                raise TriggerBoardError(f"trigger board at {self.config.port}: single trigger while continuous "
                                        "triggering runs; call stop_continuous() first")
            _, t_write = self._exchange("t", None, lambda line: line.strip() == "Single trigger", 0,
                                        "'Single trigger'")
            acked = self._clock_ns()
            self._seq += 1
            # The firmware acts on the command's line end: 2 bytes at 10 bits per byte after the write.
            # (a pty or USB-CDC link is faster than the nominal baud rate: never later than the reply.)
            pulse = min(t_write + int(2 * 10 * 1e9 / self.config.baudrate), acked)
            return TriggerEvent(seq=self._seq, stamp_ns=pulse, acked_ns=acked)

    def start_continuous(self) -> None:
        """``r``: pulse continuously at :attr:`rate_hz` (the board does not answer)."""
        with self._lock:
            self._need()
            self._write_line("r")
            self._continuous = True

    def stop_continuous(self) -> None:
        """``s``: stop continuous pulsing (the board does not answer)."""
        with self._lock:
            self._need()
            self._write_line("s")
            self._continuous = False

    def _with_continuous_paused(self, fn: Callable[[], None]) -> None:
        # The firmware reads the value only when idle: stop, change, restart (as the paper's host code does).
        was = self._continuous
        if was:
            self._write_line("s")
            self._continuous = False
            time.sleep(self.config.value_delay_s)
        fn()
        if was:
            self._write_line("r")
            self._continuous = True

    def set_flash_duration_ms(self, ms: int) -> None:
        """``f`` + ``<ms>``: flash pulse length, 0-300 ms."""
        ms = _check_flash(ms)
        with self._lock:
            def go() -> None:
                self._exchange("f", ms, lambda line: "Flash duration set to" in line, self.config.retries,
                               "'Flash duration set to ...'")
            self._with_continuous_paused(go)
            self._flash_ms = ms

    def set_rate_hz(self, hz: int) -> None:
        """``c`` + ``<Hz>``: continuous trigger rate, 1-20 Hz; checks the board echoes the rate."""
        hz = _check_rate(hz)
        with self._lock:
            def go() -> None:
                def has_freq(lines: list[str]) -> bool:
                    return any("Flash frequency set to" in ln for ln in lines)

                # The last line ("Camera trigger delay ...") ends the reply; without it the frequency line is enough.
                lines, _ = self._exchange("c", hz, lambda line: "Camera trigger delay set to" in line,
                                          self.config.retries, "'Flash frequency set to <Hz>Hz'", partial_ok=has_freq)
                freq = [ln.split("Flash frequency set to", 1)[1] for ln in lines if "Flash frequency set to" in ln]
                if not freq or freq[0].strip().removesuffix("Hz").strip() != str(hz):
                    raise TriggerBoardWrongDevice(f"trigger board at {self.config.port}: 'c {hz}' answered {lines!r}")
            self._with_continuous_paused(go)
            self._rate_hz = hz
