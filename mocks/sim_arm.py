"""SimulatedArm: a pure in-process SIMULATED arm implementing `drivers.arm.Arm`.

No sockets, no SDK: for the default simulation and for users who cannot bind port 502 (the fake xArm
controller needs root). It applies the same pre-send checks as the real driver (drivers.arm_checks), plays
the trajectory's samples at `time_scale` x real time (0 = instantly), tracks the commanded state exactly
(a perfect plant), and can inject any named fault after N samples. Its state reads like an xArm's: mode 1,
state 1 moving / 2 standby / 4 stopped, and the controller error code of an injected controller fault.
"""
from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass

import numpy as np

from drivers.arm import ArmFault, ArmFaultError, ArmState, ExecutionResult, FaultListeners, TargetRejected
from drivers.arm_checks import WorkspaceCheck, prepare_stream
from drivers.joint_motion import braking
from robot_model.trajectory import TimedTrajectory
from robot_model.xarm6 import HOME_Q, XARM6_LIMITS, JointLimits

log = logging.getLogger(__name__)

_FAULT_CODES = {ArmFault.SPEED_LIMIT: 24, ArmFault.COLLISION: 31, ArmFault.JOINT_LIMIT: 23,
                ArmFault.SELF_COLLISION: 22, ArmFault.SAFETY_BOUNDARY: 35, ArmFault.EMERGENCY_STOP: 1}


@dataclass
class SimArmConfig:
    """Configuration of the simulated arm (TOML section [arm.simulated]).

    Fields:
      time_scale: 1.0 plays trajectories in real time, 0.5 twice as fast, 0.0 instantly.
      stream_rate_hz: the rate at which the trajectory is sampled and "sent" (as the real driver does).
      start_tolerance_rad: max distance between a trajectory's first sample and the arm's joints.
      initial_q_rad: joints at start-up (default: the paper's home configuration).
      check_jerk: include the finite-difference jerk in the pre-send limit check.
    """

    time_scale: float = 1.0
    stream_rate_hz: float = 100.0
    start_tolerance_rad: float = 0.01
    initial_q_rad: tuple[float, ...] = tuple(float(v) for v in HOME_Q)
    check_jerk: bool = True

    def __post_init__(self) -> None:
        if not self.time_scale >= 0.0:
            raise ValueError(f"time_scale: must be >= 0, got {self.time_scale}")
        if not 1.0 <= self.stream_rate_hz <= 1000.0:
            raise ValueError(f"stream_rate_hz: must be in [1, 1000], got {self.stream_rate_hz}")
        if not self.start_tolerance_rad > 0:
            raise ValueError(f"start_tolerance_rad: must be > 0, got {self.start_tolerance_rad}")
        if len(self.initial_q_rad) != 6:
            raise ValueError(f"initial_q_rad: must have 6 values, got {len(self.initial_q_rad)}")


class SimulatedArm:
    """SIMULATED 6-DoF arm (see the module docstring). Thread-safe: stop()/hold() may come from any thread."""

    driver_name = "simulated"

    def __init__(self, config: SimArmConfig | None = None, limits: JointLimits = XARM6_LIMITS,
                 workspace_check: WorkspaceCheck | None = None) -> None:
        self.cfg = config or SimArmConfig()
        self.limits = limits
        self.workspace_check = workspace_check
        self._lock = threading.RLock()
        self._exec_lock = threading.Lock()
        self._q = np.array(self.cfg.initial_q_rad, dtype=float)
        self._qd = np.zeros(6)
        self._qdd = np.zeros(6)
        self._state = 4
        self._error_code = 0
        self._connected = False
        self._fault: ArmFaultError | None = None
        self._request: ArmFault | None = None
        self._injection: tuple[ArmFault, int] | None = None
        self._streaming = False
        self._listeners = FaultListeners()
        self.sent_log: list[tuple[int, np.ndarray]] = []  # (time.monotonic_ns, q) of every "sent" sample

    def __repr__(self) -> str:
        return f"SimulatedArm(simulated, q={np.round(self._q, 4).tolist()}, state={self._state})"

    # ------------------------------------------------------------------ lifecycle
    def connect(self) -> None:
        with self._lock:
            self._connected = True
            if self._fault is None:
                self._state = 2
        log.info("simulated arm connected (no hardware)")

    def disconnect(self) -> None:
        self.stop()
        with self._lock:
            self._connected = False

    def __enter__(self) -> "SimulatedArm":
        self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        self.disconnect()

    def add_fault_listener(self, listener) -> None:
        self._listeners.add(listener)

    @property
    def connected(self) -> bool:
        return self._connected

    @property
    def fault(self) -> ArmFaultError | None:
        return self._fault

    @property
    def streaming(self) -> bool:
        return self._streaming

    @property
    def commanded_q(self) -> np.ndarray:
        """The last commanded joints (a perfect plant: equal to the joints)."""
        with self._lock:
            return self._q.copy()

    # ------------------------------------------------------------------ fault injection
    def inject_fault(self, fault: ArmFault, after_samples: int = 0) -> None:
        """Make the next execution fail with `fault` once `after_samples` samples have been played."""
        with self._lock:
            self._injection = (fault, int(after_samples))

    def set_joint_positions(self, q: np.ndarray) -> None:
        """Teleport the simulated joints (test/scenario setup)."""
        with self._lock:
            self._q = np.asarray(q, dtype=float).reshape(6).copy()

    # ------------------------------------------------------------------ state
    def read_state(self) -> ArmState:
        self._require_connected()
        with self._lock:
            return ArmState(q=self._q.copy(), dq=self._qd.copy(), mode=1, state=self._state,
                            error_code=self._error_code, warn_code=0, stamp_ns=time.time_ns(), connected=True,
                            moving=self._streaming, fault=self._fault.fault if self._fault else None)

    def _require_connected(self) -> None:
        if not self._connected:
            from drivers.arm import ArmConnectionError
            raise ArmConnectionError("simulated arm: not connected (call connect())")

    def _latch(self, err: ArmFaultError) -> None:
        with self._lock:
            if self._fault is not None:
                return
            self._fault = err
            self._error_code = err.error_code
            self._state = 4
            self._qd[:] = 0.0
            self._qdd[:] = 0.0
        log.error("simulated arm fault latched: %s", err)
        self._listeners.notify(err)

    # ------------------------------------------------------------------ motion
    def execute(self, traj: TimedTrajectory, speed_scale: float = 1.0) -> ExecutionResult:
        """Check `traj` like the real driver, then play its samples; see drivers.arm.Arm."""
        self._require_connected()
        if self._fault is not None:
            raise ArmFaultError(self._fault.fault, f"latched, call clear_faults() first: {self._fault.message}",
                                self._fault.error_code)
        period = 1.0 / self.cfg.stream_rate_hz
        with self._lock:
            q_now = self._q.copy()
        samples = prepare_stream(traj, self.limits, period, speed_scale, q_now, self.cfg.start_tolerance_rad,
                                 self.workspace_check, check_jerk=self.cfg.check_jerk)
        if not self._exec_lock.acquire(blocking=False):
            raise TargetRejected("another trajectory is executing; stop() or hold() it first")
        try:
            return self._play(samples)
        finally:
            self._exec_lock.release()

    def _play(self, samples: TimedTrajectory) -> ExecutionResult:
        t_start = time.monotonic()
        t0 = time.monotonic_ns()
        jitter: list[float] = []
        with self._lock:
            self._request = None
            self._state = 2
            self._streaming = True
        sent = 0
        err: ArmFaultError | None = None
        try:
            for k in range(samples.n_samples):
                if self.cfg.time_scale > 0:
                    deadline = t0 + int(samples.t_s[k] * self.cfg.time_scale * 1e9)
                    now = time.monotonic_ns()
                    if deadline > now:
                        time.sleep((deadline - now) * 1e-9)
                    jitter.append(max(time.monotonic_ns() - deadline, 0) * 1e-9)
                with self._lock:
                    request = self._request
                    injection = self._injection
                if request == ArmFault.HOLD_REQUESTED:
                    self._brake()
                    err = ArmFaultError(ArmFault.HOLD_REQUESTED, f"held on request after {sent} samples")
                    break
                if request == ArmFault.STOP_REQUESTED:
                    err = ArmFaultError(ArmFault.STOP_REQUESTED, f"stopped on request after {sent} samples")
                    break
                if injection is not None and sent >= injection[1]:
                    fault = injection[0]
                    with self._lock:
                        self._injection = None
                    err = ArmFaultError(fault, f"simulated {fault.value} injected at sample {k}",
                                        _FAULT_CODES.get(fault, 0))
                    break
                with self._lock:
                    self._q = samples.q[k].copy()
                    self._qd = samples.qd[k].copy()
                    self._qdd = samples.qdd[k].copy()
                    self._state = 1
                    self.sent_log.append((time.monotonic_ns(), self._q.copy()))
                sent += 1
        finally:
            with self._lock:
                self._streaming = False
                self._qd[:] = 0.0
                self._qdd[:] = 0.0
                if self._state == 1:
                    self._state = 2
        result = ExecutionResult(ok=err is None, samples_sent=sent, duration_s=time.monotonic() - t_start,
                                 final_q=self._q.copy(), send_jitter_s=np.asarray(jitter))
        if err is None:
            result.message = f"simulated: reached the end of the trajectory ({samples.n_samples} samples)"
        else:
            result.fault, result.message, result.error_code = err.fault, err.message, err.error_code
            if err.fault == ArmFault.STOP_REQUESTED:
                with self._lock:
                    self._state = 4
            elif not err.fault.is_request:
                self._latch(err)
        return result

    def _brake(self) -> None:
        with self._lock:
            q, qd, qdd = self._q.copy(), self._qd.copy(), self._qdd.copy()
        stop = braking(q, qd, qdd, self.limits, dt_s=1.0 / self.cfg.stream_rate_hz)
        t0 = time.monotonic_ns()
        for k in range(1, stop.n_samples):
            if self.cfg.time_scale > 0:
                deadline = t0 + int(stop.t_s[k] * self.cfg.time_scale * 1e9)
                now = time.monotonic_ns()
                if deadline > now:
                    time.sleep((deadline - now) * 1e-9)
            with self._lock:
                self._q = self.limits.clip(stop.q[k])
                self.sent_log.append((time.monotonic_ns(), self._q.copy()))

    def stop(self) -> None:
        """Stop at once (state 4); an execution in progress ends with STOP_REQUESTED."""
        with self._lock:
            if self._streaming:
                self._request = ArmFault.STOP_REQUESTED
            self._state = 4
            self._qd[:] = 0.0
        self._wait_idle()

    def hold(self) -> None:
        """Brake smoothly (jerk-limited) from the commanded state and hold."""
        with self._lock:
            if self._streaming:
                self._request = ArmFault.HOLD_REQUESTED
            elif self._fault is None:
                self._state = 2
        self._wait_idle()

    def _wait_idle(self, timeout_s: float = 5.0) -> None:
        deadline = time.monotonic() + timeout_s
        while self._streaming and time.monotonic() < deadline:
            time.sleep(0.002)

    def clear_faults(self) -> None:
        """Clear a latched fault; EMERGENCY_STOP and SERVO_ERROR are not software-clearable (as on the arm)."""
        self._require_connected()
        with self._lock:
            if self._fault is not None and not self._fault.recoverable:
                raise ArmFaultError(self._fault.fault, f"simulated {self._fault.fault.value} cannot be cleared by "
                                                       f"software", self._fault.error_code)
            self._fault = None
            self._error_code = 0
            self._state = 2
