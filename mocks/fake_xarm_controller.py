"""A fake UFACTORY xArm6 control box that the UNMODIFIED `xarm-python-sdk` 1.18.4 connects to.

SIMULATED HARDWARE. It speaks the SDK's real wire protocol on a loopback address (read from the SDK's
`core/wrapper/uxbus_cmd_tcp.py`, `x3/base.py` and `x3/report.py`; measured facts in
shared/reference/DRIVERS.md §1.5-1.6):

- port 502: the "private Modbus-TCP" command socket. Request `u16 trans_id | u16 prot_id | u16 len |
  u8 register | params`, reply `u16 trans_id | u16 prot_id | u16 len = 2 + n | u8 register | u8 status |
  data`; ints big-endian, fp32 little-endian; status bits 0x40 error, 0x20 warning, 0x10 not ready.
- ports 30001 (normal, 145 bytes), 30002 (rich, 284 bytes) and 30003 (real, 87 bytes): report streams,
  `u32 length | state|mode<<4 | u16 cmdnum | 7 f32 joints | 6 f32 TCP pose | 7 f32 torques | ...`.

Behind the sockets a simulated plant runs at `plant_rate_hz`: joints follow the servo-j target (mode 1)
with a speed limit, or move to a joint target with speed/acceleration limits (modes 0 and 6), or follow a
joint velocity (mode 4). The state machine follows the real box: `set_mode` takes effect at `set_state(0)`;
an error stops motion (state 4) and sets the 0x40 status bit on every reply until `clean_error`, after
which `motion_enable` + `set_mode` + `set_state(0)` are needed again.

Errors raised by the plant itself: C23 (a servo/joint target outside the controller's joint limits),
C24 (the servo target runs ahead of the joint by more than `servo_lag_limit_rad`, i.e. the commanded speed
exceeds what the joint can do). Injected: any error code (C31 collision, C24, C23, ...), optionally after
the N-th servo command; a disconnect (all client sockets closed); a hung controller (commands received
but neither executed nor answered for a while); a slow one (every reply late, `slow_replies`).

Every received command is logged with its arrival time (`command_log()`, `servo_log()`), which is what
tests check the driver against. Bind one `127.0.0.N` per test: the SDK's ports are fixed, and binding 502
needs root (or CAP_NET_BIND_SERVICE); `FakeControllerBindError` says why when it cannot.
"""
from __future__ import annotations

import logging
import math
import os
import socket
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from robot_model.xarm6 import JointLimits, limit_table_for_serial, limits_for_table, mdh_fk

log = logging.getLogger(__name__)

CONTROL_PORT = 502
REPORT_NORMAL_PORT = 30001
REPORT_RICH_PORT = 30002
REPORT_REAL_PORT = 30003
ALL_PORTS = (CONTROL_PORT, REPORT_NORMAL_PORT, REPORT_RICH_PORT, REPORT_REAL_PORT)

# Registers (xarm/core/config/x_config.py: XCONF.UxbusReg).
REG_GET_VERSION = 1
REG_GET_ROBOT_SN = 2
REG_SYSTEM_CONTROL = 10
REG_MOTION_EN = 11
REG_SET_STATE = 12
REG_GET_STATE = 13
REG_GET_CMDNUM = 14
REG_GET_ERROR = 15
REG_CLEAN_ERR = 16
REG_CLEAN_WAR = 17
REG_SET_MODE = 19
REG_MOVE_JOINT = 23
REG_MOVE_SERVOJ = 29
REG_SET_TCP_JERK = 31
REG_SET_TCP_MAXACC = 32
REG_SET_JOINT_JERK = 33
REG_SET_JOINT_MAXACC = 34
REG_SET_TCP_OFFSET = 35
REG_SET_LOAD_PARAM = 36
REG_SET_COLLIS_SENS = 37
REG_SET_TEACH_SENS = 38
REG_SAVE_CONF = 40
REG_GET_TCP_POSE = 41
REG_GET_JOINT_POS = 42
REG_SET_COLLIS_REB = 60
REG_SET_SELF_COLLIS_CHECK = 77
REG_VC_SET_JOINTV = 81
REG_FEEDBACK_CHECK = 253
REG_SET_FEEDBACK_TYPE = 254

REGISTER_NAMES = {
    REG_GET_VERSION: "GET_VERSION", REG_GET_ROBOT_SN: "GET_ROBOT_SN", REG_SYSTEM_CONTROL: "SYSTEM_CONTROL",
    REG_MOTION_EN: "MOTION_EN", REG_SET_STATE: "SET_STATE", REG_GET_STATE: "GET_STATE",
    REG_GET_CMDNUM: "GET_CMDNUM", REG_GET_ERROR: "GET_ERROR", REG_CLEAN_ERR: "CLEAN_ERR",
    REG_CLEAN_WAR: "CLEAN_WAR", REG_SET_MODE: "SET_MODE", REG_MOVE_JOINT: "MOVE_JOINT",
    REG_MOVE_SERVOJ: "MOVE_SERVOJ", REG_SET_TCP_JERK: "SET_TCP_JERK", REG_SET_TCP_MAXACC: "SET_TCP_MAXACC",
    REG_SET_JOINT_JERK: "SET_JOINT_JERK", REG_SET_JOINT_MAXACC: "SET_JOINT_MAXACC",
    REG_SET_TCP_OFFSET: "SET_TCP_OFFSET", REG_SET_LOAD_PARAM: "SET_LOAD_PARAM",
    REG_SET_COLLIS_SENS: "SET_COLLIS_SENS", REG_SET_TEACH_SENS: "SET_TEACH_SENS", REG_SAVE_CONF: "SAVE_CONF",
    REG_GET_TCP_POSE: "GET_TCP_POSE", REG_GET_JOINT_POS: "GET_JOINT_POS", REG_SET_COLLIS_REB: "SET_COLLIS_REB",
    REG_SET_SELF_COLLIS_CHECK: "SET_SELF_COLLIS_CHECK", REG_VC_SET_JOINTV: "VC_SET_JOINTV",
    REG_FEEDBACK_CHECK: "FEEDBACK_CHECK", REG_SET_FEEDBACK_TYPE: "SET_FEEDBACK_TYPE",
}

STATUS_ERROR = 0x40
STATUS_WARN = 0x20
STATUS_NOT_READY = 0x10

# Controller error codes the plant raises itself (UFACTORY ControllerErrorCodeMap).
C23_JOINT_LIMIT = 23
C24_SPEED_LIMIT = 24
C31_COLLISION = 31

# Controller states (SDK docs): 1 moving, 2 standby, 3 paused, 4 stopped.
STATE_MOVING = 1
STATE_STANDBY = 2
STATE_PAUSED = 3
STATE_STOPPED = 4


_next_host_index: int | None = None


class FakeControllerBindError(OSError):
    """The fake could not bind one of the SDK's fixed ports on its loopback address."""


@dataclass
class FakeXArmConfig:
    """Parameters of the simulated control box and plant.

    Fields:
      plant_rate_hz: plant integration rate (the real box's servo loop runs at 250 Hz).
      max_joint_speed_rad_s: per-joint speed the simulated joints can reach (180 deg/s).
      max_joint_acc_rad_s2: acceleration limit of point-to-point moves (modes 0 and 6).
      servo_lag_limit_rad: mode 1 raises C24 when a servo target is further than this from the joint
        (the joint cannot follow: the commanded speed exceeds max_joint_speed_rad_s).
      report_real_hz / report_normal_hz / report_rich_hz: report rates of ports 30003 / 30001 / 30002
        (the real box: 100 / 5 / 5 Hz).
      serial_number: the arm's SN as GET_VERSION/GET_ROBOT_SN report it. Characters [2:6] must be digits
        (the SDK parses them): "XI1200..." is an older unit (type-6 joint limits), "XI1305..." and later a
        1305-series unit with narrower J2/J3 limits (OLD_SERIES_SN / NEW_SERIES_SN below).
      control_box_serial: the control box SN (second SN field of GET_VERSION).
      firmware: the firmware version "major.minor.rev" (>= 1.8.6 switches the SDK to protocol id 3).
      initial_q_rad: joint positions at power-up.
      initial_enabled: motors enabled at power-up (state 4 "stopped" until set_state(0) either way).
      limits: the controller's own joint limits (C23 outside them); None: the table of serial_number's series,
        as the real box enforces its own.
      stuck_stopped: set_state(0) is acknowledged but the box stays in state 4 (as with an engaged
        emergency stop whose error was cleared, or a brake fault): the driver must not report it ready.
      locked_mode: set_mode is acknowledged but the mode stays this one (another client holds the box); None
        for normal behaviour.
    """

    plant_rate_hz: float = 250.0
    max_joint_speed_rad_s: float = math.pi
    max_joint_acc_rad_s2: float = 20.0
    servo_lag_limit_rad: float = 0.15
    report_real_hz: float = 100.0
    report_normal_hz: float = 5.0
    report_rich_hz: float = 5.0
    serial_number: str = "XI1200FAKE01"
    control_box_serial: str = "AC1200FAKE01"
    firmware: str = "2.5.0"
    initial_q_rad: tuple[float, ...] = (0.0, -0.7853981633974483, -0.7853981633974483, 0.0, 0.0,
                                        1.5707963267948966)
    initial_enabled: bool = False
    limits: JointLimits | None = None
    stuck_stopped: bool = False
    locked_mode: int | None = None

    def __post_init__(self) -> None:
        for name in ("plant_rate_hz", "max_joint_speed_rad_s", "max_joint_acc_rad_s2", "servo_lag_limit_rad",
                     "report_real_hz", "report_normal_hz", "report_rich_hz"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and v > 0):
                raise ValueError(f"{name}: must be > 0, got {v!r}")
        if len(self.initial_q_rad) != 6:
            raise ValueError(f"initial_q_rad: must have 6 values, got {len(self.initial_q_rad)}")
        if len(self.version.encode()) > 39:
            raise ValueError(f"serial_number/control_box_serial/firmware: the version string {self.version!r} "
                             f"must fit 39 bytes (the 40-byte reply needs a NUL)")
        if not self.serial_number[2:6].isdigit():
            raise ValueError(f"serial_number: characters [2:6] must be digits (the SDK parses them), "
                             f"got {self.serial_number!r}")
        if self.limits is None:
            self.limits = limits_for_table(limit_table_for_serial(self.serial_number))

    @property
    def version(self) -> str:
        """The GET_VERSION string: "<axis>,<type>,<SN>,<control box SN>,v<major.minor.rev>"."""
        return f"6,6,{self.serial_number},{self.control_box_serial},v{self.firmware}"


#: A serial number of an older xArm6 (type-6 joint limits) and of a 1305-series unit (narrower J2/J3).
OLD_SERIES_SN = "XI1200FAKE01"
NEW_SERIES_SN = "XI1305FAKE01"


@dataclass(frozen=True)
class CommandRecord:
    """One command received on port 502: arrival time (time.monotonic_ns), register, decoded params."""

    stamp_ns: int
    register: int
    name: str
    params: tuple
    answered: bool  # False when the controller was hung and dropped it


@dataclass(frozen=True)
class ServoRecord:
    """One servo-j command (register 29): arrival time (time.monotonic_ns) and the 6 joint targets (rad)."""

    stamp_ns: int
    q: np.ndarray
    accepted: bool  # False when refused (error present, wrong mode, not ready, hung)


class _Plant:
    """Joint state, targets and the controller state machine. All access under the controller's lock."""

    def __init__(self, cfg: FakeXArmConfig) -> None:
        self.cfg = cfg
        self.q = np.array(cfg.initial_q_rad, dtype=float)
        self.qd = np.zeros(6)
        self.enabled = cfg.initial_enabled
        self.mode = 0
        self.pending_mode = 0
        self.state = STATE_STOPPED
        self.error_code = 0
        self.warn_code = 0
        self.servo_target: np.ndarray | None = None
        self.p2p_target: np.ndarray | None = None
        self.p2p_speed = 0.35
        self.p2p_acc = 8.7
        self.vel_cmd = np.zeros(6)
        self.vel_until = 0.0
        self.collision_sens = 3
        self.teach_sens = 3
        self.tcp_offset = [0.0] * 6
        self.tcp_load = [0.0] * 4

    @property
    def ready(self) -> bool:
        return self.enabled and self.error_code == 0 and self.state not in (STATE_STOPPED, 5)

    def raise_error(self, code: int) -> None:
        """An error stops motion at once and latches until clean_error."""
        self.error_code = int(code)
        self.state = STATE_STOPPED
        self._halt()

    def stop(self) -> None:
        self.state = STATE_STOPPED
        self._halt()

    def _halt(self) -> None:
        self.qd[:] = 0.0
        self.servo_target = None
        self.p2p_target = None
        self.vel_cmd[:] = 0.0

    def step(self, dt: float, now: float) -> None:
        if self.state not in (0, STATE_MOVING, STATE_STANDBY) or not self.enabled or self.error_code:
            self.qd[:] = 0.0
            return
        q_prev = self.q.copy()
        vmax = self.cfg.max_joint_speed_rad_s
        moving = False
        if self.mode == 1 and self.servo_target is not None:
            err = self.servo_target - self.q
            self.q = self.q + np.clip(err, -vmax * dt, vmax * dt)
            moving = bool(np.any(np.abs(self.servo_target - self.q) > 1e-9))
        elif self.mode in (0, 6) and self.p2p_target is not None:
            self._step_p2p(dt)
            moving = self.p2p_target is not None
        elif self.mode == 4 and now < self.vel_until:
            self.q = self.q + np.clip(self.vel_cmd, -vmax, vmax) * dt
            moving = bool(np.any(self.vel_cmd != 0))
        self.qd = (self.q - q_prev) / dt
        if not self.cfg.limits.within(self.q, tol=1e-6):
            self.q = self.cfg.limits.clip(self.q)
            self.raise_error(C23_JOINT_LIMIT)
            return
        self.state = STATE_MOVING if moving or np.any(np.abs(self.qd) > 1e-9) else STATE_STANDBY

    def _step_p2p(self, dt: float) -> None:
        """Per-joint move toward p2p_target: speed <= p2p_speed, accel <= p2p_acc, stopping in time."""
        assert self.p2p_target is not None
        err = self.p2p_target - self.q
        v_stop = np.sqrt(2.0 * self.p2p_acc * np.abs(err))
        v_des = np.sign(err) * np.minimum(self.p2p_speed, v_stop)
        dv = np.clip(v_des - self.qd, -self.p2p_acc * dt, self.p2p_acc * dt)
        v = self.qd + dv
        step = v * dt
        overshoot = np.abs(step) >= np.abs(err)
        step = np.where(overshoot, err, step)
        self.q = self.q + step
        if np.all(np.abs(self.p2p_target - self.q) < 1e-7):
            self.q = self.p2p_target.copy()
            self.p2p_target = None


def _f32le(values) -> bytes:
    return struct.pack(f"<{len(values)}f", *[float(v) for v in values])


def _tcp_pose_mm_rpy(q: np.ndarray) -> list[float]:
    """Flange pose [x, y, z mm, roll, pitch, yaw rad] from UFACTORY's modified-DH FK (what the box reports)."""
    T = mdh_fk(q)
    R = T[:3, :3]
    pitch = math.atan2(-R[2, 0], math.hypot(R[0, 0], R[1, 0]))
    roll = math.atan2(R[2, 1], R[2, 2])
    yaw = math.atan2(R[1, 0], R[0, 0])
    return [*(T[:3, 3] * 1000.0).tolist(), roll, pitch, yaw]


class FakeXArmController:
    """SIMULATED xArm6 control box on `host` (ports 502, 30001-30003) with a simulated plant.

    Usage: `with FakeXArmController("127.0.0.7") as fake: arm = XArmAPI("127.0.0.7", forbid_uds=True)`.
    `start()` raises FakeControllerBindError when a port cannot be bound (not root, address in use).
    """

    def __init__(self, host: str = "127.0.0.2", config: FakeXArmConfig | None = None) -> None:
        if not host.startswith("127."):
            raise ValueError(f"host: the fake binds loopback addresses only (127.x.y.z), got {host!r}")
        self.host = host
        self.cfg = config or FakeXArmConfig()
        self._lock = threading.RLock()
        self._plant = _Plant(self.cfg)
        self._plant_t: float | None = None  # time.monotonic() up to which the plant is integrated
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._listeners: list[socket.socket] = []
        self._clients: list[socket.socket] = []
        self._commands: list[CommandRecord] = []
        self._servo: list[ServoRecord] = []
        self._hang_until = 0.0
        self._hang_count = 0
        self._hang_armed = False
        self._hang_duration = 0.0
        self._reply_delay_s = 0.0
        # gate_command(): register, params (None: any), count, until, timeout
        self._gate: tuple[int, tuple | None, int, Callable[[], bool], float] | None = None
        self._pending_injection: tuple[int, int] | None = None  # (code, after_n_servo)
        self._servo_since_injection = 0
        self._cmd_count = 0
        self._started = False

    # ------------------------------------------------------------------ lifecycle
    def __repr__(self) -> str:
        return f"FakeXArmController(simulated, host={self.host!r})"

    def start(self) -> "FakeXArmController":
        if self._started:
            return self
        try:
            for port in ALL_PORTS:
                s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
                s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                # Explicit timeout: the SDK sets a process-wide default of 1 s (DRIVERS.md §1.6.5).
                s.settimeout(0.2)
                try:
                    s.bind((self.host, port))
                except OSError as e:
                    s.close()
                    raise FakeControllerBindError(
                        e.errno, f"cannot bind {self.host}:{port} for the fake xArm controller ({e.strerror}); "
                                 f"ports < 1024 need root or CAP_NET_BIND_SERVICE "
                                 f"(running as uid {os.getuid()})") from e
                s.listen(8)
                self._listeners.append(s)
        except FakeControllerBindError:
            self._close_listeners()
            raise
        self._started = True
        with self._lock:
            self._plant_t = time.monotonic()
        self._spawn(self._plant_loop, "plant")
        handlers = {CONTROL_PORT: self._serve_control, REPORT_NORMAL_PORT: self._serve_report,
                    REPORT_RICH_PORT: self._serve_report, REPORT_REAL_PORT: self._serve_report}
        for s, port in zip(self._listeners, ALL_PORTS):
            self._spawn(self._accept_loop, f"accept-{port}", s, port, handlers[port])
        log.info("simulated xArm controller listening on %s (502, 30001-30003)", self.host)
        return self

    def stop(self) -> None:
        self._stop.set()
        self._close_listeners()
        self.drop_connections()
        for t in self._threads:
            t.join(timeout=2.0)
        self._threads.clear()
        self._started = False

    def __enter__(self) -> "FakeXArmController":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    @classmethod
    def on_free_loopback(cls, first: int = 20, last: int = 250, config: FakeXArmConfig | None = None,
                         ) -> "FakeXArmController":
        """Start a fake on a fresh 127.0.0.N (N in [first, last]) whose four ports are free.

        Successive calls in one process move on to the next address (from a pid-dependent start), so an SDK
        client left over from an earlier test, which retries its report socket every 2 s, never reaches a
        later test's fake. Raises FakeControllerBindError (with the reason) if no address can be bound.
        """
        global _next_host_index
        span = last - first + 1
        if _next_host_index is None:
            _next_host_index = (os.getpid() * 7) % span
        last_err: FakeControllerBindError | None = None
        for _ in range(span):
            host = f"127.0.0.{first + _next_host_index % span}"
            _next_host_index += 1
            fake = cls(host, config)
            try:
                return fake.start()
            except FakeControllerBindError as e:
                last_err = e
                if e.errno in (13, 1):  # EACCES / EPERM: no other address will do better
                    raise
        assert last_err is not None
        raise last_err

    def _spawn(self, fn, name: str, *args) -> None:
        t = threading.Thread(target=fn, args=args, name=f"fake-xarm-{self.host}-{name}", daemon=True)
        self._threads.append(t)
        t.start()

    def _close_listeners(self) -> None:
        for s in self._listeners:
            try:
                s.close()
            except OSError:
                pass
        self._listeners.clear()

    # ------------------------------------------------------------------ observation (for tests)
    @property
    def q(self) -> np.ndarray:
        with self._lock:
            return self._plant.q.copy()

    @property
    def qd(self) -> np.ndarray:
        with self._lock:
            return self._plant.qd.copy()

    @property
    def mode(self) -> int:
        with self._lock:
            return self._plant.mode

    @property
    def state(self) -> int:
        with self._lock:
            return self._plant.state

    @property
    def error_code(self) -> int:
        with self._lock:
            return self._plant.error_code

    @property
    def warn_code(self) -> int:
        with self._lock:
            return self._plant.warn_code

    @property
    def enabled(self) -> bool:
        with self._lock:
            return self._plant.enabled

    @property
    def n_clients(self) -> int:
        with self._lock:
            return len(self._clients)

    def is_holding(self) -> bool:
        """True when the simulated joints are not moving (stopped, standby or paused, zero velocity)."""
        with self._lock:
            p = self._plant
            return p.state != STATE_MOVING and bool(np.all(p.qd == 0.0))

    def command_log(self) -> list[CommandRecord]:
        with self._lock:
            return list(self._commands)

    def servo_log(self) -> list[ServoRecord]:
        with self._lock:
            return list(self._servo)

    def clear_logs(self) -> None:
        with self._lock:
            self._commands.clear()
            self._servo.clear()

    def set_controller_state(self, mode: int, state: int, enabled: bool) -> None:
        """Put the box in `mode`/`state` with the motors `enabled` (test setup: what another client or a
        power cycle left; motors off implies state 4). Nothing moves."""
        if not enabled and state != STATE_STOPPED:
            raise ValueError("motors off: the controller is stopped (state 4)")
        with self._lock:
            p = self._plant
            p._halt()
            p.enabled, p.mode, p.pending_mode, p.state = bool(enabled), int(mode), int(mode), int(state)

    def set_joint_positions(self, q: np.ndarray) -> None:
        """Teleport the simulated joints (test setup only; the arm must be stopped)."""
        with self._lock:
            self._plant.q = np.asarray(q, dtype=float).reshape(6).copy()
            self._plant.qd[:] = 0.0

    # ------------------------------------------------------------------ fault injection
    def inject_error(self, code: int, after_servo_commands: int | None = None) -> None:
        """Raise controller error `code` (e.g. 24 speed, 31 collision, 23 joint limit) now, or when the
        `after_servo_commands`-th accepted servo-j command from now arrives."""
        with self._lock:
            if after_servo_commands is None:
                self._plant.raise_error(code)
            else:
                self._pending_injection = (int(code), int(after_servo_commands))
                self._servo_since_injection = 0

    def inject_warning(self, code: int) -> None:
        with self._lock:
            self._plant.warn_code = int(code)

    def drop_connections(self) -> None:
        """Close every client connection (command and reports), as a cable pull or a controller reboot
        would. The plant holds its position (it stops any motion); new connections are accepted."""
        with self._lock:
            clients = list(self._clients)
            self._clients.clear()
            self._plant.servo_target = None
            self._plant.p2p_target = None
            self._plant.vel_cmd[:] = 0.0
        for c in clients:
            try:
                c.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            try:
                c.close()
            except OSError:
                pass

    def external_command(self, mode: int | None = None, state: int | None = None) -> None:
        """What another client (UFACTORY Studio, a second SDK) would do: set_mode(mode) + set_state(0), or
        set_state(4) for state=4 (stop). The driver must notice it from the reports."""
        with self._lock:
            p = self._plant
            if state == STATE_STOPPED:
                p.stop()
            if mode is not None:
                p.pending_mode = int(mode)
                if p.ready or p.state == STATE_STOPPED and p.error_code == 0 and p.enabled:
                    p.mode = int(mode)
                    p.state = STATE_STANDBY
                    p.servo_target = None
                    p.p2p_target = None

    def hang(self, duration_s: float | None = None, after_commands: int = 0) -> None:
        """Simulate a hung controller: after `after_commands` more commands, commands are received and
        logged but neither executed nor answered, for `duration_s` (None: until `unhang()`)."""
        with self._lock:
            self._hang_count = int(after_commands)
            self._hang_duration = math.inf if duration_s is None else float(duration_s)
            self._hang_armed = True

    def gate_servo(self, after_servo: int, until: Callable[[], bool], timeout_s: float = 30.0) -> None:
        """Answer the `after_servo`-th next servo-j command (executed as usual) only once until() is true, or
        after timeout_s: one late reply, so that a test acts at a known point of a stream on a quiet or a
        loaded machine (the SDK waits for every servo-j reply; other connections are served meanwhile)."""
        self.gate_command(REG_MOVE_SERVOJ, until, after=after_servo, timeout_s=timeout_s)

    def gate_command(self, register: int, until: Callable[[], bool], params: tuple | None = None, after: int = 1,
                     timeout_s: float = 30.0) -> None:
        """Answer the `after`-th next command to `register` (with decoded `params`, None: any) only once until()
        is true, or after timeout_s; it is executed at once, as usual. One gate at a time (a new one replaces
        the last). E.g. gate_command(REG_SET_STATE, until, params=(0,)): a test acts between a set_state(0)
        taking effect and its caller learning so."""
        with self._lock:
            self._gate = (int(register), None if params is None else tuple(params), max(int(after), 1), until,
                          float(timeout_s))

    def _take_gate(self, frame: bytes) -> tuple[Callable[[], bool], float] | None:
        """Count one command against gate_command(); the gate's (until, timeout) when it is this one."""
        with self._lock:
            if self._gate is None or len(frame) < 7:
                return None
            reg, params, n, until, timeout_s = self._gate
            if frame[6] != reg or (params is not None and self._decode_params(reg, frame[7:]) != params):
                return None
            if n > 1:
                self._gate = (reg, params, n - 1, until, timeout_s)
                return None
            self._gate = None
            return until, timeout_s

    def _wait_gate(self, until: Callable[[], bool], deadline: float) -> None:
        try:
            while not until() and time.monotonic() < deadline and not self._stop.is_set():
                time.sleep(0.001)
        except Exception:  # noqa: BLE001 - a test's action failed: say so, keep serving
            log.exception("fake xArm %s: the gate_servo() action failed", self.host)

    def slow_replies(self, delay_s: float) -> None:
        """Answer every later command `delay_s` late (a slow, overloaded controller; 0 = normal)."""
        with self._lock:
            self._reply_delay_s = max(float(delay_s), 0.0)

    def unhang(self) -> None:
        with self._lock:
            self._hang_armed = False
            self._hang_until = 0.0

    # ------------------------------------------------------------------ plant
    def _plant_loop(self) -> None:
        dt = 1.0 / self.cfg.plant_rate_hz
        next_t = time.monotonic()
        while not self._stop.is_set():
            next_t += dt
            now = time.monotonic()
            if next_t > now:
                time.sleep(next_t - now)
            else:
                next_t = now  # fell behind: the next step integrates the time lost, in sub-steps
            with self._lock:
                self._advance_plant(time.monotonic())

    def _advance_plant(self, now: float) -> None:
        """Integrate the plant from its last step to `now` (time.monotonic, s) in equal sub-steps of at most
        1 / plant_rate_hz. Called under self._lock by the plant thread and before every command and report, so
        the simulated joints move through the time that passed even when this process was descheduled (a
        real control box runs in real time: a host stall must not make its joints lag the servo targets and
        raise C24). At most 1 s is integrated at once (a longer stall freezes the simulated time)."""
        if self._plant_t is None:
            return  # plant thread not started yet
        dt = 1.0 / self.cfg.plant_rate_hz
        elapsed = min(now - self._plant_t, 1.0)
        if elapsed < 1e-4:
            return
        n = max(1, math.ceil(elapsed / dt - 1e-9))
        h = elapsed / n
        for i in range(1, n + 1):
            self._plant.step(h, self._plant_t + i * h)
        self._plant_t = now

    # ------------------------------------------------------------------ sockets
    def _accept_loop(self, listener: socket.socket, port: int, handler) -> None:
        while not self._stop.is_set():
            try:
                conn, _ = listener.accept()
            except socket.timeout:
                continue
            except OSError:
                return
            conn.settimeout(0.2)
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            with self._lock:
                self._clients.append(conn)
            self._spawn(handler, f"client-{port}", conn, port)

    def _forget(self, conn: socket.socket) -> None:
        with self._lock:
            if conn in self._clients:
                self._clients.remove(conn)
        try:
            conn.close()
        except OSError:
            pass

    def _alive(self, conn: socket.socket) -> bool:
        with self._lock:
            return conn in self._clients and not self._stop.is_set()

    def _serve_control(self, conn: socket.socket, port: int) -> None:
        buf = b""
        try:
            while self._alive(conn):
                try:
                    data = conn.recv(4096)
                except socket.timeout:
                    continue
                if not data:
                    break
                buf += data
                while len(buf) >= 6:
                    length = struct.unpack(">H", buf[4:6])[0] + 6
                    if len(buf) < length:
                        break
                    frame, buf = buf[:length], buf[length:]
                    reply = self._handle_frame(frame)
                    gate = self._take_gate(frame) if reply is not None else None
                    if gate is not None:
                        until, timeout_s = gate
                        deadline = time.monotonic() + timeout_s
                        self._wait_gate(until, deadline)
                    if reply is not None:
                        if self._reply_delay_s:
                            self._stop.wait(self._reply_delay_s)
                        conn.sendall(reply)
        except OSError:
            pass
        finally:
            self._forget(conn)

    def _serve_report(self, conn: socket.socket, port: int) -> None:
        rate = {REPORT_REAL_PORT: self.cfg.report_real_hz, REPORT_NORMAL_PORT: self.cfg.report_normal_hz,
                REPORT_RICH_PORT: self.cfg.report_rich_hz}[port]
        dt = 1.0 / rate
        next_t = time.monotonic()
        try:
            conn.settimeout(2.0)
            while self._alive(conn):
                conn.sendall(self._report_packet(port))
                next_t += dt
                delay = next_t - time.monotonic()
                if delay > 0:
                    self._stop.wait(delay)
                else:
                    next_t = time.monotonic()
        except OSError:
            pass
        finally:
            self._forget(conn)

    # ------------------------------------------------------------------ commands
    def _is_hung(self, now: float) -> bool:
        if self._hang_armed:
            if self._hang_count > 0:
                self._hang_count -= 1
                return False
            self._hang_armed = False
            self._hang_until = now + self._hang_duration
        return now < self._hang_until

    def _handle_frame(self, frame: bytes) -> bytes | None:
        trans_id, prot_id, _length = struct.unpack(">HHH", frame[:6])
        if len(frame) < 7 or prot_id not in (2, 3):
            # The SDK's heartbeat (prot 1) needs no answer; standard Modbus-TCP (prot 0, GPIO) is not modelled.
            return None
        reg = frame[6]
        params = frame[7:]
        stamp = time.monotonic_ns()
        with self._lock:
            self._advance_plant(time.monotonic())
            if self._is_hung(time.monotonic()):
                self._commands.append(CommandRecord(stamp, reg, REGISTER_NAMES.get(reg, f"REG_{reg}"),
                                                    self._decode_params(reg, params), answered=False))
                if reg == REG_MOVE_SERVOJ:
                    self._servo.append(ServoRecord(stamp, np.array(struct.unpack("<7f", params[:28])[:6]), False))
                return None
            data = self._execute(reg, params, stamp)
            p = self._plant
            status = 0
            if p.error_code:
                status |= STATUS_ERROR
            if p.warn_code:
                status |= STATUS_WARN
            if not p.ready:
                status |= STATUS_NOT_READY
        return struct.pack(">HHHBB", trans_id, prot_id, len(data) + 2, reg, status) + data

    @staticmethod
    def _decode_params(reg: int, params: bytes) -> tuple:
        if reg in (REG_MOVE_SERVOJ, REG_MOVE_JOINT) and len(params) >= 40:
            return struct.unpack("<10f", params[:40])
        if reg == REG_VC_SET_JOINTV and len(params) >= 28:
            return struct.unpack("<7f", params[:28]) + tuple(params[28:29])
        if reg in (REG_SET_TCP_OFFSET,) and len(params) >= 24:
            return struct.unpack("<6f", params[:24])
        return tuple(params)

    def _execute(self, reg: int, params: bytes, stamp: int) -> bytes:
        """Apply one command to the plant (lock held) and return the reply data bytes."""
        p = self._plant
        decoded = self._decode_params(reg, params)
        self._commands.append(CommandRecord(stamp, reg, REGISTER_NAMES.get(reg, f"REG_{reg}"), decoded, True))
        if reg == REG_GET_VERSION:
            return self.cfg.version.encode()[:39].ljust(40, b"\0")
        if reg == REG_GET_ROBOT_SN:
            sn, cb = self.cfg.serial_number, self.cfg.control_box_serial
            return (sn.encode() + b"\0" + cb.encode() + b"\0")[:40].ljust(40, b"\0")
        if reg == REG_MOTION_EN:
            if len(params) >= 2:
                p.enabled = bool(params[1])
                if not p.enabled:
                    p.stop()
            return b""
        if reg == REG_SET_STATE:
            s = params[0] if params else 0
            if s == 0:
                if p.error_code == 0 and p.enabled and not self.cfg.stuck_stopped:
                    p.mode = p.pending_mode if self.cfg.locked_mode is None else int(self.cfg.locked_mode)
                    p.state = STATE_STANDBY
                    p.servo_target = None
                    p.p2p_target = None
                    p.vel_cmd[:] = 0.0
            elif s in (STATE_STOPPED, 6):  # 4 immediate stop, 6 deceleration stop (immediate here)
                p.stop()
            elif s == STATE_PAUSED and p.state in (STATE_MOVING, STATE_STANDBY):
                p.state = STATE_PAUSED
            return b""
        if reg == REG_GET_STATE:
            return bytes([p.state])
        if reg == REG_GET_CMDNUM:
            return struct.pack(">H", 1 if p.p2p_target is not None else 0)
        if reg == REG_GET_ERROR:
            return bytes([p.error_code & 0xFF, p.warn_code & 0xFF])
        if reg == REG_CLEAN_ERR:
            p.error_code = 0
            return b""
        if reg == REG_CLEAN_WAR:
            p.warn_code = 0
            return b""
        if reg == REG_SET_MODE:
            p.pending_mode = params[0] if params else 0
            return b""
        if reg == REG_MOVE_SERVOJ:
            q = np.array(decoded[:6], dtype=float)
            accepted = p.ready and p.mode == 1
            self._servo.append(ServoRecord(stamp, q, accepted))
            if accepted:
                self._accept_servo_target(q)
            return b""
        if reg == REG_MOVE_JOINT:
            q = np.array(decoded[:6], dtype=float)
            if p.ready and p.mode in (0, 6):
                if not self.cfg.limits.within(q, tol=1e-4):
                    p.raise_error(C23_JOINT_LIMIT)
                else:
                    p.p2p_target = q
                    p.p2p_speed = float(min(max(decoded[7], 1e-4), self.cfg.max_joint_speed_rad_s))
                    p.p2p_acc = float(min(max(decoded[8], 0.01), self.cfg.max_joint_acc_rad_s2))
                    p.state = STATE_MOVING
            return b""
        if reg == REG_VC_SET_JOINTV:
            if p.ready and p.mode == 4 and len(decoded) >= 7:
                p.vel_cmd = np.array(decoded[:6], dtype=float)
                duration = struct.unpack("<f", params[29:33])[0] if len(params) >= 33 else -1.0
                p.vel_until = time.monotonic() + (duration if duration > 0 else 1e9)
            return b""
        if reg == REG_SET_COLLIS_SENS:
            p.collision_sens = min(max(params[0] if params else 3, 0), 5)
            return b""
        if reg == REG_SET_TEACH_SENS:
            p.teach_sens = min(max(params[0] if params else 3, 0), 5)
            return b""
        if reg == REG_SET_TCP_OFFSET:
            p.tcp_offset = list(decoded[:6])
            return b""
        if reg == REG_GET_TCP_POSE:
            return _f32le(_tcp_pose_mm_rpy(p.q))
        if reg == REG_GET_JOINT_POS:
            if params:  # get_joint_states(num): position, velocity, effort blocks
                num = params[0] & 0x0F
                blocks = [list(p.q) + [0.0], list(p.qd) + [0.0], [0.0] * 7][:max(num, 1)]
                return b"".join(_f32le(b) for b in blocks)
            return _f32le(list(p.q) + [0.0])
        # Setters we accept without a model (jerk/acc limits, load, feedback type, collision rebound, ...).
        return b""

    def _accept_servo_target(self, q: np.ndarray) -> None:
        p = self._plant
        if self._pending_injection is not None:
            self._servo_since_injection += 1
            code, n = self._pending_injection
            if self._servo_since_injection >= n:
                self._pending_injection = None
                p.raise_error(code)
                return
        if not self.cfg.limits.within(q, tol=1e-4):
            p.raise_error(C23_JOINT_LIMIT)
            return
        if float(np.max(np.abs(q - p.q))) > self.cfg.servo_lag_limit_rad:
            p.raise_error(C24_SPEED_LIMIT)
            return
        p.servo_target = q
        if p.state == STATE_STANDBY:
            p.state = STATE_MOVING

    # ------------------------------------------------------------------ reports
    def _report_packet(self, port: int) -> bytes:
        with self._lock:
            self._advance_plant(time.monotonic())
            p = self._plant
            q = p.q.copy()
            qd = p.qd.copy()
            state, mode = p.state, p.mode
            err, warn = p.error_code, p.warn_code
            enabled = p.enabled
            collis, teach = p.collision_sens, p.teach_sens
            tcp_offset, tcp_load = list(p.tcp_offset), list(p.tcp_load)
            cmdnum = 1 if p.p2p_target is not None else 0
        pose = _tcp_pose_mm_rpy(q)
        body = bytes([(state & 0x0F) | ((mode & 0x0F) << 4)]) + struct.pack(">H", cmdnum)
        body += _f32le(list(q) + [0.0]) + _f32le(pose) + _f32le([0.0] * 7)
        if port == REPORT_REAL_PORT:
            return struct.pack(">I", 4 + len(body)) + body  # 87 bytes
        bits = 0x3F if enabled else 0x00  # 6 axes: brake released and motor enabled
        body += bytes([bits, bits, err & 0xFF, warn & 0xFF])
        body += _f32le(tcp_offset) + _f32le(tcp_load) + bytes([collis, teach]) + _f32le([0.0, 0.0, 1.0])
        if port == REPORT_NORMAL_PORT:
            return struct.pack(">I", 4 + len(body)) + body  # 145 bytes
        body += bytes([6, 6, 0, 0, 0, 0])  # arm type, axis, master id, slave id, motor tid, motor fid
        body += self.cfg.version.encode()[:30].ljust(30, b"\0")
        body += _f32le([1000.0, 1.0, 50000.0, 0.1, 1000.0,  # tcp jerk, min/max acc, min/max speed
                        20.0, 0.01, 20.0, 0.0001, 4.0,  # joint jerk, min/max acc, min/max speed
                        2.3, 2.7])  # rotation jerk, max rotation acc
        body += bytes(16)  # servo status / error codes
        body += bytes([35] * 7)  # temperatures (deg C)
        body += _f32le([0.0] + list(qd) + [0.0])  # realtime TCP speed, 7 joint speeds
        return struct.pack(">I", 4 + len(body)) + body  # 284 bytes
