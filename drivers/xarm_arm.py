"""The UFACTORY xArm6 driver over the unmodified `xarm-python-sdk` (imported lazily, here only).

Facts this driver is built on (shared/reference/DRIVERS.md §1):
- `XArmAPI(ip, is_radian=True, forbid_uds=True)`: without forbid_uds the SDK connects to
  /tmp/xarmcontroller_uds_<port> whatever IP is given. Its `SocketPort` calls
  `socket.setdefaulttimeout(1)` process-wide; we restore the previous default after connecting.
- Servo mode (mode 1): `set_servo_angle_j` is a synchronous round trip; speed/acc/mvtime are ignored and
  the controller goes to the newest target at full speed, so the host streams a smooth, time-stamped
  sample sequence (100-250 Hz). Mode 1 takes effect only after `set_state(0)`. In mode 0 the call returns
  0 and only logs a warning, so the driver checks `arm.mode` itself.
- Return codes: 0 ok, 1 controller error (status bit 0x40), 3 reply timeout, 9 not ready (state 4),
  -1 not connected, -8 out of range (client-side). Recovery: clean_error -> motion_enable -> set_mode ->
  set_state(0).
- `report_type='real'` (port 30003, 100 Hz) carries joints, state and mode but not the error/warn codes,
  so the driver polls `get_err_warn_code()` at `error_poll_hz` and treats every nonzero call code as fatal.

The stream runs on a dedicated thread, or (stream_process, the field default) in a process of its own with
its own SDK connection (drivers/xarm_stream_process.py), optionally under SCHED_FIFO (drivers/realtime.py).
Both keep absolute deadlines t0 + t_k and the missed-cycle policy of drivers/stream_schedule.py: one sample
per wake-up, the one due now, stale ones skipped (never a burst), a skip no larger than the scaled speed
limit allows, no lateness carried forward. A hold's braking is the exception: every braking sample is
sent, in order, late after a stall rather than skipped (run_braking). It sends the planned (commanded)
samples, never re-plans from measurements, and checks the call's code, the controller mode, state and
error on every cycle. A watchdog thread of this process stops the arm (state 4) over this process's
connection when the stream makes no progress for `watchdog_cycles` periods (a stalled thread or process,
or a blocked call); its window is wall time, or (`clock`, only for the fake controller: blightscout/app.py) a
drivers.run_clock.RunClock that counts only time this process was able to run (docs/base.md, "Deadlines under
load").
"""
from __future__ import annotations

import contextlib
import io
import logging
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from drivers.arm import (ArmConnectionError, ArmFault, ArmFaultError, ArmState, ExecutionResult, FaultListeners,
                         TargetRejected, describe_error_code, describe_warn_code, fault_for_error_code)
from drivers.arm_checks import WorkspaceCheck, prepare_stream
from drivers.joint_motion import braking
from drivers.realtime import apply_realtime_priority
from drivers.stream_schedule import ScheduleOutcome, run_braking, run_schedule, sleep_until_ns
from drivers.run_clock import WALL_CLOCK, ProgressWatch, RunClock, WallClock
from drivers.xarm_stream_process import (REQUEST_ABORT, REQUEST_HOLD, StreamJob, StreamProcess, StreamProcessError,
                                         refuse_in_spawn_bootstrap)
from robot_model.trajectory import TimedTrajectory
from robot_model.xarm6 import (LIMIT_TABLES, XARM6_LIMITS, JointLimits, intersect_limits, limit_table_for_serial,
                                limits_for_table)

log = logging.getLogger(__name__)

SERVO_MODE = 1
ONLINE_TRAJECTORY_MODE = 6
_STATE_STOPPED = 4
_SDK_NOT_CONNECTED = -1
_SDK_OUT_OF_RANGE = -8
_SDK_HAS_ERROR = 1
_SDK_HAS_WARN = 2
_SDK_TIMEOUT = 3
_SDK_SEND_FAILED = 8
_SDK_NOT_READY = 9

FaultListener = Callable[[ArmFaultError], None]


@dataclass
class XArmConfig:
    """Configuration of the xArm driver (TOML section [arm.xarm]).

    Fields:
      ip: controller address (the SDK's ports 502 and 30001-30003 are fixed).
      connect_timeout_s: connect() gives up with one ArmConnectionError after this long. The SDK alone
        retries GET_VERSION 100 times with its 2 s reply timeout: a box that accepts TCP but never answers
        would block it for about 3.5 minutes.
      control_mode: "servo" (mode 1: stream every sample, the primary path) or "online" (mode 6: the
        controller re-plans to each sparse target with speed/acceleration limits; no jerk limit).
      stream_rate_hz: servo stream rate, 100-250 Hz (the control box takes at most 250 Hz).
      online_rate_hz: target rate in "online" mode, 5-50 Hz.
      velocity_scale: factor in (0, 1] applied to every trajectory on top of execute()'s speed_scale.
      report_type: SDK report stream, "real" (30003, 100 Hz) or "rich" (30002, 5 Hz on the real box).
      watchdog_cycles: the watchdog stops the arm after this many periods without stream progress (>= 2).
        A real control box blocks single servo-j calls for about 190 ms now and then (DRIVERS.md §1.1, SDK
        issue #154), so it must cover ~0.2 s: 30 cycles at the default 100 Hz (scale it with the rate).
      call_timeout_s: SDK command reply timeout (the SDK's default is 2 s).
      max_stream_lag_s: the stream keeps absolute deadlines and skips samples whose deadline passed while it
        was stalled (drivers/stream_schedule.py). Once the skipped samples add up to this much trajectory
        time, and to more than half the time streamed so far, the move is stopped as STREAM_STALLED: a
        controller whose replies are slower than the period must not turn a 250 Hz stream into a 20 Hz one.
      stream_process: stream from a process of its own (drivers/xarm_stream_process.py, 'spawn' start, its
        own SDK connection to port 502: the control box takes several clients), so the GIL of this process
        (camera encoding, bus handlers, numba) never delays a sample. False: a thread of this process.
      realtime_priority: 1-99 runs the stream (its process, or its thread) under SCHED_FIFO at this priority
        where permitted, else at nice -10, and logs one line saying which (drivers/realtime.py); 0 = off.
      stop_timeout_s: how long stop() retries set_state(4) until the controller reports state 4.
      start_tolerance_rad: max distance between a trajectory's first sample and the arm's joints.
      goal_tolerance_rad: the end counts as reached when every measured joint is this close.
      settle_timeout_s: how long to wait after the last sample for the joints to settle.
      mode_switch_timeout_s: how long to wait for the reports to show the requested mode and state.
      error_poll_hz: get_err_warn_code() polling rate while not streaming (reports 'real' carry no codes).
      collision_sensitivity: 0-5 sets the controller's collision sensitivity at connect (0 = off);
        -1 leaves it unchanged. Each setting blocks about 1 s in the SDK.
      check_jerk: include the finite-difference jerk in the pre-send limit check.
      spin_s: the stream thread sleeps until this long before each deadline, then yield-spins (less
        wake-up jitter for CPU time; off by default: on a loaded host the GIL, not the sleep, dominates).
      sdk_info_log: keep the SDK's INFO chatter ("[set_state], xArm is ready to move", logger
        "origin.print") on stdout; False raises that logger to WARNING. SDK errors are always shown.
    """

    ip: str = "192.168.1.185"
    connect_timeout_s: float = 10.0
    control_mode: str = "servo"
    stream_rate_hz: float = 100.0
    online_rate_hz: float = 25.0
    velocity_scale: float = 1.0
    report_type: str = "real"
    watchdog_cycles: int = 30
    call_timeout_s: float = 0.5
    max_stream_lag_s: float = 1.0
    stop_timeout_s: float = 2.0
    start_tolerance_rad: float = 0.01
    goal_tolerance_rad: float = 0.01
    settle_timeout_s: float = 1.0
    mode_switch_timeout_s: float = 2.0
    error_poll_hz: float = 5.0
    collision_sensitivity: int = -1
    check_jerk: bool = True
    spin_s: float = 0.0
    sdk_info_log: bool = False
    stream_process: bool = False
    realtime_priority: int = 0

    def __post_init__(self) -> None:
        if self.control_mode not in ("servo", "online"):
            raise ValueError(f"control_mode: must be 'servo' or 'online', got {self.control_mode!r}")
        if not 100.0 <= self.stream_rate_hz <= 250.0:
            raise ValueError(f"stream_rate_hz: must be in [100, 250], got {self.stream_rate_hz}")
        if not 5.0 <= self.online_rate_hz <= 50.0:
            raise ValueError(f"online_rate_hz: must be in [5, 50], got {self.online_rate_hz}")
        if not 0.0 < self.velocity_scale <= 1.0:
            raise ValueError(f"velocity_scale: must be in (0, 1], got {self.velocity_scale}")
        if self.report_type not in ("real", "rich"):
            raise ValueError(f"report_type: must be 'real' or 'rich', got {self.report_type!r}")
        if int(self.watchdog_cycles) < 2:
            raise ValueError(f"watchdog_cycles: must be >= 2, got {self.watchdog_cycles}")
        for name in ("connect_timeout_s", "call_timeout_s", "max_stream_lag_s", "stop_timeout_s", "start_tolerance_rad", "goal_tolerance_rad",
                     "settle_timeout_s", "mode_switch_timeout_s", "error_poll_hz"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: must be > 0, got {getattr(self, name)}")
        if not 0.0 <= self.spin_s <= 0.005:
            raise ValueError(f"spin_s: must be in [0, 0.005], got {self.spin_s}")
        if not 0 <= int(self.realtime_priority) <= 99:
            raise ValueError(f"realtime_priority: must be 0 (off) or 1..99 (SCHED_FIFO), got {self.realtime_priority}")
        if int(self.realtime_priority) > 0 and self.spin_s > 0:
            raise ValueError("spin_s: must be 0 with realtime_priority (a SCHED_FIFO thread that spins starves "
                             "every normal thread on its core)")
        if not -1 <= int(self.collision_sensitivity) <= 5:
            raise ValueError(f"collision_sensitivity: must be -1 (unchanged) or 0..5, got {self.collision_sensitivity}")

    @property
    def mode(self) -> int:
        return SERVO_MODE if self.control_mode == "servo" else ONLINE_TRAJECTORY_MODE

    @property
    def period_s(self) -> float:
        return 1.0 / (self.stream_rate_hz if self.control_mode == "servo" else self.online_rate_hz)


@dataclass(frozen=True)
class ControllerSnapshot:
    """What the controller was doing when the driver connected: mode (0 position, 1 servo, 4 velocity, 6
    online), state (1 moving, 2 standby, 3 paused, 4 stopped) and whether the motors were enabled (None:
    the report type does not say)."""

    mode: int
    state: int
    motors_enabled: bool | None


class _Abort(Exception):
    def __init__(self, err: ArmFaultError):
        super().__init__(str(err))
        self.err = err


class _LoggedStdout(contextlib.redirect_stdout):
    """redirect_stdout into a buffer whose text is logged at debug level on exit."""

    def __init__(self) -> None:
        self._buf = io.StringIO()
        super().__init__(self._buf)

    def __exit__(self, *exc):
        out = super().__exit__(*exc)
        for line in self._buf.getvalue().splitlines():
            log.debug("xarm sdk: %s", line)
        return out


class XArmDriver:
    """`Arm` implementation for a real xArm6 (or the fake controller) through `xarm.wrapper.XArmAPI`."""

    driver_name = "xarm"

    def __init__(self, config: XArmConfig | None = None, limits: JointLimits | None = None,
                 workspace_check: WorkspaceCheck | None = None, clock: WallClock | RunClock | None = None) -> None:
        """`limits`: an extra cap on the arm's own limits (None: the connected arm's table alone). Until
        connect() has read the arm's serial number the narrowest known table is in force. `clock`: what the
        stream watchdog's window counts (default wall time; a RunClock only for a SIMULATED controller)."""
        self.cfg = config or XArmConfig()
        self.clock = clock or WALL_CLOCK
        self._limits_cap = limits
        self.limits = limits if limits is not None else XARM6_LIMITS
        #: which joint-limit table is in force (see robot_model.xarm6.LIMIT_TABLES), and the arm's identity
        self.limit_table = "xarm6-narrowest (no arm connected)"
        self.identity: dict[str, str] = {}
        self.workspace_check = workspace_check
        self._api = None
        self._lock = threading.RLock()         # driver state (not the SDK's own lock)
        self._exec_lock = threading.Lock()     # one execution at a time
        self._fault: ArmFaultError | None = None
        self._listeners = FaultListeners()
        self._q_meas = np.zeros(6)
        self._dq_meas = np.zeros(6)
        self._meas_stamp_ns = 0
        self._meas_mono = 0.0
        self._q_cmd: np.ndarray | None = None
        self._qd_cmd = np.zeros(6)
        self._qdd_cmd = np.zeros(6)
        self._streaming = False
        self._abort: ArmFaultError | None = None
        self._hold_requested = False
        #: stop() calls: how many are sending their set_state(4) now, and how many were ever made. Nothing
        #: re-enables the arm while one is in progress (_await_stops), and one made after an execution began
        #: ends it, whether or not it was streaming yet (see stop()).
        self._stop_cond = threading.Condition()   # an RLock: stop() from a signal handler on a waiting thread
        self._stops_in_flight = 0
        self._stop_seq = 0
        self._progress_mono = 0.0
        self._monitor_stop = threading.Event()
        self._monitor: threading.Thread | None = None
        self.last_jitter_p99_ms = 0.0
        self._default_socket_timeout: float | None = None
        self._report_count = 0
        self._scale = 1.0
        self._stream_proc: StreamProcess | None = None
        self._stream_proc_lost = False  # the stream process lost its own connection: restart at clear_faults()
        self._read_only = False          # connect(enable=False): nothing is written but stop()
        #: the controller's mode, state and motor enable found at connect (restore_controller() puts them back)
        self.found: ControllerSnapshot | None = None

    def __repr__(self) -> str:
        return f"XArmDriver(ip={self.cfg.ip!r}, mode={self.cfg.control_mode}, connected={self.connected})"

    # ------------------------------------------------------------------ connection
    @property
    def connected(self) -> bool:
        api = self._api
        return bool(api is not None and api.connected)

    def __enter__(self) -> "XArmDriver":
        self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        self.disconnect()

    def add_fault_listener(self, listener: FaultListener) -> None:
        """Call `listener(ArmFaultError)` on every fault as it latches (from the thread that saw it)."""
        self._listeners.add(listener)

    def connect(self, enable: bool = True) -> None:
        """Connect, clear warnings, enable the motors and enter the configured streaming mode.

        enable=False connects read-only (what `blightscout doctor` does): identity, limits, mode, state, error
        and warning are read, nothing is written to the controller (no clean_warn, motion_enable, set_mode,
        set_state, collision sensitivity, no stream process); execute()/hold()/clear_faults() then refuse,
        and stop() still works. Against the fake controller the SDK itself sends only GET_VERSION on connect
        (its idle keep-alive sends only get_cmdnum/get_state/get_err_warn_code).

        Raises ArmConnectionError when the controller cannot be reached. A controller error present at
        connect, or a refused mode switch, latches as a fault instead (clear_faults() clears it on purpose).
        A connect that raises after it began changing the controller puts back the mode, state and motor
        enable it found (restore_controller())."""
        if self.connected:
            return
        refuse_in_spawn_bootstrap()  # a stream process re-running an unguarded script never touches the arm
        self._open_api()
        api = self._api
        try:
            self._adopt_limits(api)
        except ArmConnectionError:
            self._api = None
            api.disconnect()
            raise
        code, (err, warn) = api.get_err_warn_code()
        if code != 0:
            self._api = None
            api.disconnect()
            raise ArmConnectionError(f"xArm at {self.cfg.ip}: get_err_warn_code failed with code {code}")
        self._read_only = not enable
        self.found = self._snapshot()
        if err:
            self._latch(ArmFaultError(fault_for_error_code(err), f"present at connect: {describe_error_code(err)}", err))
        if not enable:
            self._start_monitor()
            return
        try:
            if warn:
                api.clean_warn()
            if not err:
                if self.cfg.collision_sensitivity >= 0:
                    api.set_collision_sensitivity(int(self.cfg.collision_sensitivity))
                try:
                    self._enter_mode()
                except ArmFaultError as e:  # connected but not ready: report it as a fault, recover() may fix it
                    self._latch(e)
            self._start_monitor()
            self._start_stream_process(restore_on_failure=True)
        except BaseException:
            if self._api is not None:
                self.restore_controller()
                self.disconnect()
            raise

    def _wait_reports(self, n: int, timeout_s: float) -> bool:
        """Wait until `n` more reports arrived (the mode/state/motor bits then describe the controller now)."""
        target = self._report_count + n
        deadline = time.monotonic() + timeout_s
        while self._report_count < target:
            if time.monotonic() > deadline:
                return False
            time.sleep(0.005)
        return True

    def _snapshot(self) -> ControllerSnapshot:
        """Mode, state and motor enable as the reports show them now (a report sent after connect)."""
        api = self._require_api()
        self._wait_reports(1, self.cfg.mode_switch_timeout_s)
        return ControllerSnapshot(mode=int(api.mode), state=int(api.state), motors_enabled=self.motors_enabled)

    @property
    def motors_enabled(self) -> bool | None:
        """Are all six motors enabled? From the motor-enable bits of the 'rich'/'normal' reports; None with
        report_type 'real' (its reports carry no such bits) or before the first report."""
        api = self._api
        if api is None or self.cfg.report_type == "real":
            return None
        bits = list(api.motor_enable_states)[:6]
        if any(b not in (0, 1, True, False) for b in bits):
            return None
        return all(bool(b) for b in bits)

    def restore_controller(self) -> bool:
        """Put the controller back to the mode, state and motor enable found at connect (self.found): the
        mode (it takes effect at set_state(0); the arm holds, no target), then a stop or pause found
        (set_state(4)/(3)), or standby again for an arm found ready and stopped since (set_state(0)), then the motors
        off where they were off. Motors whose state the reports do not
        carry (report_type 'real') and that were stopped (state 4) are switched off: the safe side. A state 1
        (another client's motion) is not restarted: the arm is left standing. Returns whether every call
        succeeded and the reports show the mode and state found."""
        api, before = self._api, getattr(self, "found", None)
        if api is None or not api.connected or before is None:
            return False
        if self._streaming:
            self.stop()
        try:
            self._await_stops()
        except ArmFaultError as e:
            log.error("xArm %s: controller not put back: %s", self.cfg.ip, e.message)
            return False
        ok = True
        if int(api.mode) != before.mode:
            ok &= api.set_mode(before.mode) == 0
            ok &= api.set_state(0) == 0
        elif before.state in (1, 2) and int(api.state) not in (1, 2):   # stopped since (stop()): ready again
            ok &= api.set_state(0) == 0
        if before.state in (3, 4) and int(api.state) != before.state:
            ok &= api.set_state(before.state) == 0
        motors_off = before.motors_enabled is False or (before.motors_enabled is None and before.state == 4)
        if motors_off:
            ok &= api.motion_enable(False) == 0
        with self._lock:
            self._q_cmd = None
        want_state = before.state if before.state in (3, 4) else 2
        deadline = time.monotonic() + self.cfg.mode_switch_timeout_s
        first = self._report_count + 2
        while time.monotonic() < deadline:
            if self._report_count >= first and int(api.mode) == before.mode and int(api.state) == want_state:
                break
            time.sleep(0.005)
        else:
            ok = False
        log.info("xArm %s: controller put back to mode %d, state %d%s (%s)", self.cfg.ip, before.mode, before.state,
                 ", motors off" if motors_off else "", "confirmed" if ok else "NOT confirmed")
        return ok

    def _start_stream_process(self, restore_on_failure: bool = False) -> None:
        """With stream_process: (re)start the stream process and its own connection (drivers/xarm_stream_process).
        Raises ArmConnectionError (after closing this connection; at connect, after restore_controller()) when
        it does not come up."""
        if not self.cfg.stream_process:
            return
        self._close_stream_process()
        proc = StreamProcess(self.cfg.ip, self.cfg.report_type, self.cfg.call_timeout_s, self.cfg.realtime_priority,
                             self.cfg.sdk_info_log)
        try:
            note = proc.start(self.cfg.connect_timeout_s + 10.0)  # + the child's interpreter and imports
        except StreamProcessError as e:
            if restore_on_failure:
                self.restore_controller()
            self.disconnect()
            raise ArmConnectionError(f"xArm at {self.cfg.ip}: {e}") from None
        self._stream_proc = proc
        if self.cfg.realtime_priority > 0 and not note.startswith("SCHED_FIFO"):
            log.warning("xArm %s stream process (pid %s): %s", self.cfg.ip, proc.pid, note)
        else:
            log.info("xArm %s stream process (pid %s): %s", self.cfg.ip, proc.pid, note)

    def _close_stream_process(self) -> None:
        proc, self._stream_proc = self._stream_proc, None
        if proc is not None:
            proc.close()

    def _sdk_stdout(self):
        """The SDK print()s its version at import and the controller's identity at connect: keep that out of
        the CLI's output (logged at debug instead) unless sdk_info_log is set."""
        if self.cfg.sdk_info_log:
            return contextlib.nullcontext()
        return _LoggedStdout()

    def _open_api(self) -> None:
        try:
            with self._sdk_stdout():
                from xarm.wrapper import XArmAPI
        except ImportError as e:  # pragma: no cover - the SDK is a pinned dependency
            raise ArmConnectionError("xarm-python-sdk is not installed (pip install xarm-python-sdk==1.18.4)") from e
        if not self.cfg.sdk_info_log:
            logging.getLogger("origin.print").setLevel(logging.WARNING)
        previous_default = socket.getdefaulttimeout()
        try:
            api = self._connect_bounded(XArmAPI)
        finally:
            # The SDK's SocketPort set a process-wide 1 s default; every later socket of ours must not inherit it.
            socket.setdefaulttimeout(previous_default)
        if not api.connected:
            api.disconnect()
            raise ArmConnectionError(f"xArm at {self.cfg.ip}: not connected after construction")
        api.set_timeout(self.cfg.call_timeout_s)
        # The SDK's report thread re-creates its report socket after a drop, and SocketPort sets the 1 s
        # process-wide default again; restore ours whenever the connection state changes.
        self._default_socket_timeout = previous_default
        api.register_connect_changed_callback(self._on_connect_changed)
        api.register_report_callback(self._on_report, report_cartesian=False, report_joints=True,
                                     report_state=False, report_error_code=False, report_warn_code=False,
                                     report_mtable=False, report_mtbrake=False, report_cmd_num=False)
        self._api = api
        q = np.asarray(api.angles[:6], dtype=float)
        with self._lock:
            self._q_meas = q
            self._dq_meas = np.zeros(6)
            self._meas_stamp_ns = time.time_ns()
            self._meas_mono = 0.0  # no velocity from the first report (no previous sample)
            self._q_cmd = None

    def _connect_bounded(self, api_class):
        """The SDK's connect() on a helper thread, given up after connect_timeout_s.

        The SDK connects in its constructor and retries GET_VERSION up to 100 times with a 2 s reply timeout
        each; constructed with do_not_open, its connect() runs here while this thread waits at most
        connect_timeout_s. On a timeout the half-open SDK object is disconnected (its retries then fail fast)
        and one ArmConnectionError says so. Stdout is redirected around the wait only (never from the helper,
        which may outlive it)."""
        ip, limit = self.cfg.ip, self.cfg.connect_timeout_s
        api = api_class(ip, is_radian=True, forbid_uds=True, report_type=self.cfg.report_type, do_not_open=True)
        box: dict = {}

        def connect() -> None:
            try:
                api.connect()
            except Exception as e:  # noqa: BLE001 - the SDK raises bare Exception('connect socket failed')
                box["error"] = e

        worker = threading.Thread(target=connect, name=f"xarm-connect-{ip}", daemon=True)
        with self._sdk_stdout():
            worker.start()
            worker.join(limit)
        if worker.is_alive():
            threading.Thread(target=api.disconnect, name=f"xarm-abandon-{ip}", daemon=True).start()
            raise ArmConnectionError(f"xArm at {ip}: no answer within {limit:g} s (arm.connect_timeout_s); the "
                                     f"controller accepts connections but does not reply: is it still booting, "
                                     f"or is another program holding it?")
        if "error" in box:
            raise ArmConnectionError(f"xArm at {ip}: cannot connect ({box['error']}); is the controller on and "
                                     f"reachable on port 502?") from box["error"]
        return api

    def _adopt_limits(self, api) -> None:
        """Take the joint limits of the arm actually connected: its serial number picks the table the SDK
        checks every target against (robot_model.xarm6.limit_table_for_serial), intersected with the SDK's own
        table for it (should a newer SDK be narrower) and with the constructor's cap. Raises
        ArmConnectionError for a controller that is not an xArm6 or whose serial number the SDK cannot read."""
        ip = self.cfg.ip
        axis, device_type, sn = int(api.axis or 0), int(api.device_type or 0), str(api.sn or "")
        version = ".".join(str(v) for v in api.version_number) if api.version_number else "unknown"
        self.identity = {"serial": sn or "unknown", "control_box_serial": str(api.control_box_sn or "unknown"),
                         "firmware": version, "axis": str(axis), "type": str(device_type)}
        if axis != 6 or device_type != 6:
            raise ArmConnectionError(f"xArm at {ip}: the controller reports a {axis}-axis arm of type {device_type} "
                                     f"(SN {sn or 'unknown'}); blightscout models the xArm6 (6 axes, type 6) only")
        try:
            table = limit_table_for_serial(sn)
        except ValueError as e:
            raise ArmConnectionError(f"xArm at {ip}: {e}") from None
        limits = limits_for_table(table, self._limits_cap)
        sdk = self._sdk_table(sn, axis, device_type)
        if sdk is not None:
            lower, upper = sdk
            if np.any(lower > LIMIT_TABLES[table][0] + 1e-9) or np.any(upper < LIMIT_TABLES[table][1] - 1e-9):
                log.warning("xArm %s: the SDK's joint-limit table for SN %s is narrower than ours (%s); using both",
                            ip, sn, table)
            limits = intersect_limits(limits, JointLimits(lower, upper, limits.velocity, limits.acceleration,
                                                          limits.jerk))
        if self._limits_cap is not None:
            limits = intersect_limits(limits, self._limits_cap)
        self.limits = limits
        self.limit_table = table
        log.info("xArm %s: SN %s, firmware %s, joint-limit table %s", ip, sn, version, table)

    @staticmethod
    def _sdk_table(sn: str, axis: int, device_type: int) -> tuple[np.ndarray, np.ndarray] | None:
        """(lower, upper) of the SDK's own XCONF.Robot.JOINT_LIMITS entry for this arm, chosen by the SDK's rule."""
        try:
            from xarm.core.config.x_config import XCONF
        except ImportError:  # pragma: no cover
            return None
        key = device_type
        if sn and sn[2:6].isdigit() and 1305 <= int(sn[2:6]) < 8500:
            key = int(f"{axis}1305")
        table = XCONF.Robot.JOINT_LIMITS.get(axis, {}).get(key)
        if not table or len(table) < 6:
            return None
        return np.array([t[0] for t in table[:6]], dtype=float), np.array([t[1] for t in table[:6]], dtype=float)

    def _on_connect_changed(self, item: dict) -> None:
        socket.setdefaulttimeout(self._default_socket_timeout)

    def disconnect(self) -> None:
        """Stop any motion, stop the monitor and the stream process, and close the SDK's sockets."""
        if self._streaming:
            self.stop()
        self._close_stream_process()
        self._monitor_stop.set()
        if self._monitor is not None:
            self._monitor.join(timeout=2.0)
            self._monitor = None
        api, self._api = self._api, None
        if api is not None:
            try:
                api.release_report_callback(self._on_report)
                api.release_connect_changed_callback(self._on_connect_changed)
            except Exception:  # noqa: BLE001 - best effort while tearing down
                pass
            api.disconnect()

    def _on_report(self, item: dict) -> None:
        """SDK report thread: joint positions (rad) of each report; dq by finite difference."""
        joints = item.get("joints")
        if joints is None:
            return
        q = np.asarray(joints[:6], dtype=float)
        now = time.monotonic()
        with self._lock:
            dt = now - self._meas_mono
            if 1e-4 < dt < 0.5:
                self._dq_meas = (q - self._q_meas) / dt
            self._q_meas = q
            self._meas_mono = now
            self._meas_stamp_ns = time.time_ns()
            self._report_count += 1

    # ------------------------------------------------------------------ state
    def _require_api(self):
        api = self._api
        if api is None:
            raise ArmConnectionError(f"xArm at {self.cfg.ip}: not connected (call connect())")
        return api

    def _require_writable(self):
        api = self._require_api()
        if self._read_only:
            raise ArmConnectionError(f"xArm at {self.cfg.ip}: connected read-only (connect(enable=False)); "
                                     f"reconnect with enable=True to move or clear faults")
        return api

    def read_state(self) -> ArmState:
        api = self._require_api()
        with self._lock:
            q, dq, stamp = self._q_meas.copy(), self._dq_meas.copy(), self._meas_stamp_ns
            fault = self._fault.fault if self._fault else None
        return ArmState(q=q, dq=dq, mode=int(api.mode), state=int(api.state), error_code=int(api.error_code),
                        warn_code=int(api.warn_code), stamp_ns=stamp, connected=bool(api.connected),
                        moving=self._streaming or int(api.state) == 1, fault=fault)

    @property
    def fault(self) -> ArmFaultError | None:
        """The latched fault, if any."""
        return self._fault

    @property
    def streaming(self) -> bool:
        return self._streaming

    @property
    def commanded_q(self) -> np.ndarray | None:
        """The last joint target sent (rad), or None when unknown (after connect, a stop or a mode switch).
        New motions start from it: integrating from the commanded state keeps the target sequence continuous."""
        with self._lock:
            return None if self._q_cmd is None else self._q_cmd.copy()

    def _start_reference(self) -> np.ndarray:
        q_cmd = self.commanded_q
        return q_cmd if q_cmd is not None else self._measured_q()

    def _latch(self, err: ArmFaultError) -> None:
        if err.fault.is_request:
            return
        with self._lock:
            first = self._fault is None
            if first:
                self._fault = err
        if first:
            log.error("xArm %s fault latched: %s", self.cfg.ip, err)
            self._listeners.notify(err)

    def _fault_from_code(self, code: int, what: str) -> ArmFaultError:
        """Name the fault behind a nonzero SDK return code (queries the controller for code 1)."""
        api = self._api
        if code in (_SDK_NOT_CONNECTED, _SDK_SEND_FAILED) or api is None or not api.connected:
            return ArmFaultError(ArmFault.DISCONNECTED, f"{what}: the controller at {self.cfg.ip} is not connected "
                                                        f"(code {code})")
        if code == _SDK_HAS_ERROR:
            c, (err, warn) = api.get_err_warn_code()
            if c == 0 and err:
                return ArmFaultError(fault_for_error_code(err), f"{what}: {describe_error_code(err)}", err, warn)
            return ArmFaultError(ArmFault.CONTROLLER_ERROR, f"{what}: controller reported an error (code 1)")
        if code == _SDK_HAS_WARN:
            warn = int(api.warn_code)
            return ArmFaultError(ArmFault.CONTROLLER_WARNING, f"{what}: {describe_warn_code(warn)}", 0, warn)
        if code == _SDK_TIMEOUT:
            return ArmFaultError(ArmFault.CALL_TIMEOUT, f"{what}: no reply within {self.cfg.call_timeout_s} s")
        if code == _SDK_NOT_READY:
            return ArmFaultError(ArmFault.STOPPED, f"{what}: controller not ready to move (state {api.state})")
        if code == _SDK_OUT_OF_RANGE:
            return ArmFaultError(ArmFault.JOINT_LIMIT, f"{what}: the SDK refused a joint target out of range")
        return ArmFaultError(ArmFault.SDK_ERROR, f"{what}: SDK returned code {code}")

    # ------------------------------------------------------------------ modes
    def _enter_mode(self, since: int | None = None) -> None:
        """motion_enable -> set_mode -> set_state(0), then wait until the reports show the mode and a
        ready state. Raises ArmFaultError if the controller refuses, and STOP_REQUESTED (a request: nothing
        latches) when a stop() is made meanwhile, or was made after stop number `since` (execute()'s start).
        Waits for any stop() in progress first (_await_stops)."""
        api = self._require_api()
        mode = self.cfg.mode
        seq = self._await_stops()
        if since is not None and seq != since:
            raise ArmFaultError(ArmFault.STOP_REQUESTED, "stopped on request before the move began")
        for name, fn in (("motion_enable", lambda: api.motion_enable(True)),
                         ("set_mode", lambda: api.set_mode(mode)),
                         ("set_state(0)", lambda: api.set_state(0))):
            code = fn()
            if code != 0:
                raise self._fault_from_code(code, name)
        # Judge by reports sent after set_state(0): one already in flight still says state 4 / old mode.
        first_report = self._report_count + 2
        deadline = time.monotonic() + self.cfg.mode_switch_timeout_s
        while time.monotonic() < deadline:
            if self._stop_seq != seq:
                raise ArmFaultError(ArmFault.STOP_REQUESTED, f"stopped on request while entering mode {mode}")
            if self._report_count >= first_report and api.mode == mode and api.state in (1, 2):
                break
            time.sleep(0.005)
        else:
            c, (err, _warn) = api.get_err_warn_code()
            if c == 0 and err:
                raise ArmFaultError(fault_for_error_code(err), f"entering mode {mode}: {describe_error_code(err)}", err)
            raise ArmFaultError(ArmFault.MODE_CHANGED, f"controller did not reach mode {mode} / ready state within "
                                                       f"{self.cfg.mode_switch_timeout_s} s (mode {api.mode}, "
                                                       f"state {api.state})")
        with self._lock:
            self._q_cmd = None

    def _ensure_mode(self, since: int | None = None) -> None:
        """Enter the streaming mode unless the controller is in it and ready. The state is asked for (one
        GET_STATE round trip), not taken from the reports: a report sent just before a stop() can arrive after
        it and still say standby (seen under load: the first sample then met state 4). `since`: as for
        _enter_mode."""
        api = self._require_api()
        code, state = api.get_state()
        if api.mode != self.cfg.mode or code != 0 or state not in (1, 2):
            self._enter_mode(since)

    def _await_stops(self) -> int:
        """Wait until no stop() is sending its set_state(4) and return the number of stop() calls made so far.

        A stop() runs on its caller's thread (an operator, the interlock, a signal handler) and its commands
        share the SDK's one command lock with everything else: under load its set_state(4) was seen reaching
        the controller 35 ms after the execution it ended had returned, after the next execute()'s
        motion_enable/set_mode/set_state(0), leaving the arm stopped (the next move then failed, MODE_CHANGED,
        after the mode-switch wait), and its confirmation loop, seeing that standby, sent set_state(4) again.
        A re-enable therefore never overtakes a stop() in progress. Raises STOP_REQUESTED when one is still in
        progress after the longest a stop can take (stop_timeout_s of retries plus one blocked set and get)."""
        limit = self.cfg.stop_timeout_s + 2.0 * self.cfg.call_timeout_s + 1.0
        with self._stop_cond:
            if self._stops_in_flight:
                log.info("xArm %s: waiting for the stop in progress before enabling the arm", self.cfg.ip)
                if not self._stop_cond.wait_for(lambda: self._stops_in_flight == 0, limit):
                    raise ArmFaultError(ArmFault.STOP_REQUESTED, f"a stop() is still in progress after {limit:g} s: "
                                                                 f"the arm is not enabled again")
            return self._stop_seq

    # ------------------------------------------------------------------ monitor
    def _start_monitor(self) -> None:
        self._monitor_stop.clear()
        self._monitor = threading.Thread(target=self._monitor_loop, name=f"xarm-monitor-{self.cfg.ip}", daemon=True)
        self._monitor.start()

    def _monitor_loop(self) -> None:
        """Latch controller errors and disconnects that happen while no trajectory is streaming."""
        period = 1.0 / self.cfg.error_poll_hz
        while not self._monitor_stop.wait(period):
            api = self._api
            if api is None:
                return
            if not api.connected:
                self._latch(ArmFaultError(ArmFault.DISCONNECTED, f"connection to {self.cfg.ip} lost"))
                continue
            if self._streaming:
                continue  # the stream checks every call itself; no extra traffic in its cycle
            code, (err, warn) = api.get_err_warn_code()
            if code == 0 and err:
                self._latch(ArmFaultError(fault_for_error_code(err), describe_error_code(err), err, warn))

    # ------------------------------------------------------------------ commands
    def _measured_q(self) -> np.ndarray:
        with self._lock:
            return self._q_meas.copy()

    def execute(self, traj: TimedTrajectory, speed_scale: float = 1.0) -> ExecutionResult:
        """Stream `traj` (checked first; see drivers.arm_checks) and block until it ends or faults."""
        self._require_writable()
        if self._fault is not None:
            raise ArmFaultError(self._fault.fault, f"latched, call clear_faults() first: {self._fault.message}",
                                self._fault.error_code, self._fault.warn_code)
        period = self.cfg.period_s
        samples = prepare_stream(traj, self.limits, period, speed_scale * self.cfg.velocity_scale,
                                 self._start_reference(), self.cfg.start_tolerance_rad, self.workspace_check,
                                 check_jerk=self.cfg.check_jerk)
        if not self._exec_lock.acquire(blocking=False):
            raise TargetRejected("another trajectory is executing; stop() or hold() it first")
        self._scale = speed_scale * self.cfg.velocity_scale
        try:
            try:
                since = self._await_stops()   # a stop() from before this call is finished; one after it ends it
                self._ensure_mode(since)
            except ArmFaultError as e:
                self._latch(e)
                return ExecutionResult(ok=False, fault=e.fault, message=e.message, error_code=e.error_code,
                                       final_q=self._measured_q())
            return self._run_stream(samples, period, since)
        finally:
            self._exec_lock.release()

    def _run_stream(self, samples: TimedTrajectory, period: float, since: int) -> ExecutionResult:
        """Stream `samples`, stop on a fault, a request or a stall, and say how it ended. `since`: the number
        of stop() calls made when execute() began; one made since, before the stream began (it could not end
        a stream then), ends it before its first sample."""
        box: dict = {}
        self._abort = None
        self._hold_requested = False
        self._progress_mono = time.monotonic()
        self._streaming = True   # from here a stop() sets _abort itself; one made before is counted in _stop_seq
        if self._stop_seq != since and self._abort is None:
            self._abort = ArmFaultError(ArmFault.STOP_REQUESTED, "stopped on request before the move began")
        done = threading.Event()
        streamer = threading.Thread(target=self._stream_thread, args=(samples, period, box, done),
                                    name=f"xarm-stream-{self.cfg.ip}", daemon=True)
        watchdog = threading.Thread(target=self._watchdog_thread, args=(period, done),
                                    name=f"xarm-watchdog-{self.cfg.ip}", daemon=True)
        self._watchdog_stop: bool | None = None  # the watchdog's stop attempt: confirmed / not / none made
        t0 = time.monotonic()
        if self._abort is not None:
            pass   # stopped before the first sample: nothing is sent
        elif self.cfg.stream_process:
            watchdog.start()
            self._stream_via_process(samples, period, box)
        else:
            streamer.start()
            watchdog.start()
            streamer.join()
        done.set()
        if watchdog.ident is not None:   # started
            watchdog.join()
        self._streaming = False
        jitter = np.asarray(box.get("jitter", []))
        latency = np.asarray(box.get("latency", []))
        if jitter.size:
            self.last_jitter_p99_ms = float(np.percentile(jitter, 99) * 1e3)
        err: ArmFaultError | None = self._abort or box.get("error")
        result = ExecutionResult(ok=False, samples_sent=int(box.get("sent", 0)), duration_s=time.monotonic() - t0,
                                 samples_skipped=int(box.get("skipped", 0)),
                                 max_tracking_error_rad=float(box.get("tracking", 0.0)),
                                 send_jitter_s=jitter, call_latency_s=latency)
        if err is None:
            err = self._settle(samples.q[-1])
        if err is not None:
            stop_confirmed = self._watchdog_stop
            if stop_confirmed is None and (not err.fault.is_request or err.fault == ArmFault.STOP_REQUESTED):
                stop_confirmed = self._stop_controller()
            if err.fault in (ArmFault.STREAM_STALLED, ArmFault.CALL_TIMEOUT) and not stop_confirmed:
                err = self._disconnect_cause(err)
            if stop_confirmed is not None and err.fault != ArmFault.STOP_REQUESTED:
                err = ArmFaultError(err.fault, f"{err.message}; {self._stop_outcome(stop_confirmed)}",
                                    err.error_code, err.warn_code)
            if not err.fault.is_request:
                self._latch(err)
            result.fault, result.message, result.error_code = err.fault, err.message, err.error_code
            result.stop_confirmed = stop_confirmed
        else:
            result.ok = True
            result.message = f"reached the end of the trajectory ({samples.n_samples} samples)"
        result.duration_s = time.monotonic() - t0
        result.final_q = self._measured_q()
        return result

    def _send(self, q: np.ndarray) -> int:
        api = self._api
        if api is None:
            return _SDK_NOT_CONNECTED
        if self.cfg.control_mode == "servo":
            return api.set_servo_angle_j(q.tolist(), is_radian=True)
        # Mode 6: the controller re-plans to each sparse target under these caps (no jerk limit).
        return api.set_servo_angle(angle=q.tolist(), speed=float(np.min(self.limits.velocity)) * self._scale,
                                   mvacc=float(np.min(self.limits.acceleration)) * self._scale ** 2,
                                   wait=False, is_radian=True)

    def _check_cycle(self, code: int, k: int) -> None:
        """Raise _Abort unless the call succeeded and the controller is still streaming, error-free."""
        if self._abort is not None:
            raise _Abort(self._abort)
        if code != 0:
            raise _Abort(self._fault_from_code(code, f"stream sample {k}"))
        api = self._api
        if api is None or not api.connected:
            raise _Abort(ArmFaultError(ArmFault.DISCONNECTED, f"stream sample {k}: connection lost"))
        if api.error_code:
            err = int(api.error_code)
            raise _Abort(ArmFaultError(fault_for_error_code(err), f"stream sample {k}: {describe_error_code(err)}", err))
        if api.mode != self.cfg.mode:
            raise _Abort(ArmFaultError(ArmFault.MODE_CHANGED, f"stream sample {k}: controller in mode {api.mode}, "
                                                              f"expected {self.cfg.mode}"))
        if api.state == _STATE_STOPPED:
            raise _Abort(ArmFaultError(ArmFault.STOPPED, f"stream sample {k}: controller stopped (state 4)"))

    def _stream_thread(self, samples: TimedTrajectory, period: float, box: dict, done: threading.Event) -> None:
        """Stream `samples` on their absolute deadlines by the missed-cycle policy of drivers.stream_schedule
        (one sample per wake-up, the one due now; stale ones skipped, never sent in a burst)."""
        realtime_note = apply_realtime_priority(self.cfg.realtime_priority)  # this thread only (Linux)
        if realtime_note:
            log.info("xArm %s stream thread: %s", self.cfg.ip, realtime_note)
        out = ScheduleOutcome()
        box["jitter"], box["latency"] = out.jitter_s, out.latency_s
        tracking = [0.0]

        def send(k: int) -> None:
            if self._abort is not None:
                raise _Abort(self._abort)
            q = samples.q[k]
            code = self._send(q)
            self._check_cycle(code, k)
            with self._lock:
                self._q_cmd, self._qd_cmd, self._qdd_cmd = q, samples.qd[k], samples.qdd[k]
                tracking[0] = max(tracking[0], float(np.max(np.abs(self._q_meas - q))))
            self._progress_mono = time.monotonic()

        try:
            run_schedule(np.round(samples.t_s * 1e9).astype(np.int64), send, period_s=period,
                         max_lost_s=self.cfg.max_stream_lag_s,
                         positions=samples.q, max_step=self._max_step(period), should_hold=lambda: self._hold_requested,
                         sleep_until=lambda deadline: sleep_until_ns(deadline, self.cfg.spin_s), outcome=out)
            if out.stopped == "hold":
                self._brake(period, out)
                raise _Abort(ArmFaultError(ArmFault.HOLD_REQUESTED, f"held on request after {out.sent} samples"))
            if out.stopped == "slow":
                raise _Abort(self._too_slow(out.message, samples.n_samples))
        except _Abort as a:
            box["error"] = a.err
        except Exception as e:  # noqa: BLE001 - anything unexpected must still stop the arm
            log.exception("stream thread failed")
            box["error"] = ArmFaultError(ArmFault.SDK_ERROR, f"stream thread raised {type(e).__name__}: {e}")
        finally:
            box["sent"] = out.sent
            box["skipped"] = out.skipped
            box["tracking"] = tracking[0]

    def _stream_via_process(self, samples: TimedTrajectory, period: float, box: dict) -> None:
        """Stream `samples` from the stream process (same schedule and policy as _stream_thread), forward
        stop/hold to it, follow its progress for commanded_q and the tracking error, and put its outcome in
        `box` as _stream_thread does."""
        proc = self._stream_proc
        box["jitter"], box["latency"], box["sent"], box["skipped"] = [], [], 0, 0
        if proc is None or not proc.alive():
            box["error"] = ArmFaultError(ArmFault.SDK_ERROR, "the stream process is not running (clear_faults() "
                                                             "restarts it)")
            return
        cfg = self.cfg
        proc.submit(StreamJob(t_s=samples.t_s, q=samples.q, qd=samples.qd, qdd=samples.qdd, period_s=period,
                              mode=cfg.mode, online_speed=float(np.min(self.limits.velocity)) * self._scale,
                              online_mvacc=float(np.min(self.limits.acceleration)) * self._scale ** 2,
                              max_step=self._max_step(period), max_lost_s=cfg.max_stream_lag_s, spin_s=cfg.spin_s,
                              limits=self.limits, mode_wait_s=cfg.mode_switch_timeout_s))
        tracking, seen, give_up = 0.0, -1, None
        while True:
            res = proc.poll_result(period)
            if self._abort is not None:
                proc.request.value = REQUEST_ABORT
                # The child ends at its next sample, or when a blocked call times out; never wait longer.
                give_up = give_up or time.monotonic() + cfg.call_timeout_s + 2.0
            elif self._hold_requested:
                proc.request.value = REQUEST_HOLD
            k = int(proc.last_index.value)
            if 0 <= k != seen and self._abort is None:
                seen = k
                with self._lock:
                    self._q_cmd, self._qd_cmd, self._qdd_cmd = samples.q[k], samples.qd[k], samples.qdd[k]
                    tracking = max(tracking, float(np.max(np.abs(self._q_meas - samples.q[k]))))
            if res is not None:
                break
            if give_up is not None and time.monotonic() > give_up:
                log.error("xArm %s: the stream process (pid %s) did not end after a stop; ending it", cfg.ip, proc.pid)
                self._close_stream_process()
                res = {"kind": "died", "message": "the stream process did not answer after a stop and was ended",
                       "sent": max(seen + 1, 0), "skipped": 0, "jitter": [], "latency": []}
                break
        box.update(jitter=res.get("jitter", []), latency=res.get("latency", []), sent=res.get("sent", 0),
                   skipped=res.get("skipped", 0), tracking=tracking)
        if res.get("q_cmd") is not None and self._abort is None:
            with self._lock:
                self._q_cmd, self._qd_cmd, self._qdd_cmd = res["q_cmd"], res["qd_cmd"], res["qdd_cmd"]
        if res["kind"] in ("disconnected", "died", "exception"):
            self._stream_proc_lost = True
        err = self._fault_from_stream_end(res, samples.n_samples)
        if err is not None:
            box["error"] = err

    def _fault_from_stream_end(self, res: dict, n_samples: int) -> ArmFaultError | None:
        """The fault behind a stream process's result (the same faults and words as _check_cycle)."""
        kind, k = res["kind"], res.get("k", res.get("last_index", -1))
        if self._abort is not None:
            return self._abort
        if kind == "done":
            return None
        if kind == "hold":
            return ArmFaultError(ArmFault.HOLD_REQUESTED, f"held on request after {res.get('sent', 0)} samples")
        if kind == "slow":
            return self._too_slow(res["message"], n_samples)
        if kind == "code":
            return self._fault_from_code(int(res["code"]), f"stream sample {k}")
        if kind == "disconnected":
            return ArmFaultError(ArmFault.DISCONNECTED, f"stream sample {k}: connection lost")
        if kind == "error_code":
            err = int(res["error_code"])
            return ArmFaultError(fault_for_error_code(err), f"stream sample {k}: {describe_error_code(err)}", err)
        if kind == "mode":
            return ArmFaultError(ArmFault.MODE_CHANGED, f"stream sample {k}: controller in mode {res['mode']}, "
                                                        f"expected {self.cfg.mode}")
        if kind == "stopped":
            return ArmFaultError(ArmFault.STOPPED, f"stream sample {k}: controller stopped (state 4)")
        if kind == "abort":
            return ArmFaultError(ArmFault.STOP_REQUESTED, "stopped on request")
        return ArmFaultError(ArmFault.SDK_ERROR, f"stream process: {kind}: {res.get('message', '')}")

    def _max_step(self, period: float) -> np.ndarray:
        """How far (rad, per joint) a skip may move the target in one period: the joint speed limit at the
        execution's speed scale, the speed the operator allowed (drivers/stream_schedule.py)."""
        return self.limits.velocity * self._scale * period

    def _too_slow(self, message: str, n_samples: int) -> ArmFaultError:
        return ArmFaultError(ArmFault.STREAM_STALLED,
                             f"the controller answers too slowly: {message} ({n_samples} samples in the move; "
                             f"arm.max_stream_lag_s {self.cfg.max_stream_lag_s:g})")

    def _brake(self, period: float, out: ScheduleOutcome) -> None:
        """Stream a jerk-limited deceleration from the commanded state to standstill (for hold()): every sample
        in order, none skipped, late after a stall (drivers.stream_schedule.run_braking); its sends are
        counted in `out`."""
        with self._lock:
            if self._q_cmd is None:
                return
            q, qd, qdd = self._q_cmd.copy(), self._qd_cmd.copy(), self._qdd_cmd.copy()
        stop = braking(q, qd, qdd, self.limits, dt_s=period)

        def send(k: int) -> None:
            qk = self.limits.clip(stop.q[k])
            code = self._send(qk)
            if code != 0 or self._abort is not None:
                raise _Abort(self._abort or self._fault_from_code(code, f"braking sample {k}"))
            with self._lock:
                self._q_cmd, self._qd_cmd, self._qdd_cmd = qk, stop.qd[k], stop.qdd[k]
            self._progress_mono = time.monotonic()

        run_braking(stop, send, period_s=period, outcome=out,
                    sleep_until=lambda deadline: sleep_until_ns(deadline, self.cfg.spin_s))

    def _watchdog_thread(self, period: float, done: threading.Event) -> None:
        limit = self.cfg.watchdog_cycles * period
        watch = ProgressWatch(self.clock) if self.clock.simulated else None   # SIMULATED controller: run time
        while not done.wait(period):
            proc = self._stream_proc if self.cfg.stream_process else None
            progress = self._progress_mono if proc is None else max(self._progress_mono, proc.progress_ns.value * 1e-9)
            stalled = time.monotonic() - progress if watch is None else watch.stalled(progress)
            if stalled > limit and self._abort is None:
                self._abort = ArmFaultError(ArmFault.STREAM_STALLED,
                                            f"no stream progress for {stalled * 1e3:.0f} ms (> {self.cfg.watchdog_cycles} "
                                            f"cycles of {period * 1e3:.1f} ms)")
                self._watchdog_stop = self._stop_controller()
                return

    def _stop_outcome(self, confirmed: bool) -> str:
        """What is known about the stop after a fault, in words (never claims more than the controller said)."""
        if confirmed:
            return "arm stopped (controller confirmed state 4)"
        api = self._api
        if api is None or not api.connected:
            return "stop NOT confirmed: the connection is lost, the arm's state is unknown (check it)"
        return (f"stop sent but NOT confirmed within {self.cfg.stop_timeout_s:g} s: the controller does not answer, "
                f"the arm's state is unknown (check it)")

    def _disconnect_cause(self, err: ArmFaultError) -> ArmFaultError:
        """A stall or timeout caused by a lost connection is named DISCONNECTED. Called after an unconfirmed
        stop attempt, which itself ends as soon as the SDK notices a closed socket (about 0.6 s after the peer
        went away: 6 empty reads 0.1 s apart), so no extra wait is needed here."""
        api = self._api
        if api is None or not api.connected:
            return ArmFaultError(ArmFault.DISCONNECTED, f"connection to {self.cfg.ip} lost ({err.message})")
        return err

    def _settle(self, q_goal: np.ndarray) -> ArmFaultError | None:
        deadline = time.monotonic() + self.cfg.settle_timeout_s
        while True:
            err = float(np.max(np.abs(self._measured_q() - q_goal)))
            if err <= self.cfg.goal_tolerance_rad:
                return None
            api = self._api
            if api is not None and api.error_code:
                e = int(api.error_code)
                return ArmFaultError(fault_for_error_code(e), f"while settling: {describe_error_code(e)}", e)
            if time.monotonic() > deadline:
                return ArmFaultError(ArmFault.NOT_REACHED, f"joints {err:.4f} rad from the goal after "
                                                           f"{self.cfg.settle_timeout_s} s (tolerance "
                                                           f"{self.cfg.goal_tolerance_rad} rad)")
            time.sleep(0.005)

    def _stop_controller(self) -> bool:
        """set_state(4) until the controller reports state 4 or stop_timeout_s passes."""
        api = self._api
        if api is None or not api.connected:
            return False
        deadline = time.monotonic() + self.cfg.stop_timeout_s
        while time.monotonic() < deadline:
            code = api.set_state(_STATE_STOPPED)
            if code == 0:
                c, state = api.get_state()
                if c == 0 and state == _STATE_STOPPED:
                    with self._lock:
                        self._q_cmd = None
                    return True
            if not api.connected:
                return False
            time.sleep(0.01)
        log.error("xArm %s: could not confirm state 4 within %.1f s", self.cfg.ip, self.cfg.stop_timeout_s)
        return False

    def stop(self) -> bool:
        """Stop now (controller state 4, motors stay enabled and hold position); ends any execution, also one
        that has not begun streaming yet (it returns STOP_REQUESTED without sending a sample). No execute(),
        hold() or clear_faults() enables the arm again until this call has sent its set_state(4) and returned
        (_await_stops). False when the controller did not confirm state 4 within stop_timeout_s."""
        self._require_api()
        with self._stop_cond:
            self._stops_in_flight += 1
            self._stop_seq += 1   # before _streaming is read: an execution about to stream sees the count
        try:
            if self._streaming and self._abort is None:
                self._abort = ArmFaultError(ArmFault.STOP_REQUESTED, "stopped on request")
            return self._stop_controller()
        finally:
            with self._stop_cond:
                self._stops_in_flight -= 1
                self._stop_cond.notify_all()

    def hold(self) -> None:
        """Decelerate smoothly from the commanded state and hold position; idle: keep the joints where they
        are in the streaming mode. Returns when the arm is held."""
        self._require_writable()
        if self._streaming:
            self._hold_requested = True
            deadline = time.monotonic() + 5.0
            while self._streaming and time.monotonic() < deadline:
                time.sleep(0.005)
            return
        if self._fault is None:
            with self._exec_lock:
                self._ensure_mode()

    def clear_faults(self) -> None:
        """Reconnect if the connection was lost, then clean_error -> clean_warn -> motion_enable ->
        set_mode -> set_state(0). Raises ArmFaultError if the controller still reports an error."""
        if self._read_only:
            self._require_writable()
        if self._api is None or not self._api.connected:
            self._monitor_stop.set()
            if self._monitor is not None:
                self._monitor.join(timeout=2.0)
                self._monitor = None
            old, self._api = self._api, None
            if old is not None:
                try:
                    old.disconnect()
                except Exception:  # noqa: BLE001
                    pass
            self._open_api()
            self._start_monitor()
            self._start_stream_process()
        elif self.cfg.stream_process and (self._stream_proc is None or not self._stream_proc.alive()
                                          or self._stream_proc_lost):
            self._start_stream_process()
        self._stream_proc_lost = False
        api = self._api
        api.clean_error()
        api.clean_warn()
        code, (err, warn) = api.get_err_warn_code()
        if code != 0 or err:
            fault = fault_for_error_code(err) if err else ArmFault.SDK_ERROR
            raise ArmFaultError(fault, f"still present after clean_error: "
                                       f"{describe_error_code(err) if err else f'code {code}'}", err, warn)
        with self._lock:
            self._fault = None
        try:
            self._enter_mode()
        except ArmFaultError as e:
            self._latch(e)
            raise
