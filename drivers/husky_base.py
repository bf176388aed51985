"""The Clearpath Husky A200 driver: Clearpath's ROS 2 (Jazzy) platform topics over rmw_zenoh (bus.ros2).

Topics (names and types from Clearpath's documentation and sources: docs/base.md), under the platform
namespace `<ns>` (the robot's serial, `a200_0000`):
- publishes `/<ns>/cmd_vel`: geometry_msgs/TwistStamped on Jazzy (Clearpath's Platform API lists cmd_vel as
  TwistStamped), geometry_msgs/Twist on Humble ([mobile_base] cmd_vel_type). It is twist_mux's lowest-priority
  input ("external", timeout 0.5 s) and the diff_drive_controller stops the wheels 0.5 s after the last
  command (cmd_vel_timeout 0.5), so the drive loop sends at control_rate_hz (20 Hz) the whole time it drives.
- subscribes `/<ns>/platform/odom/filtered` (nav_msgs/Odometry, robot_localization's EKF, frame odom ->
  base_link) for the pose, and `/<ns>/platform/emergency_stop` (std_msgs/Bool, Sensor Data QoS, true =
  engaged; twist_mux's e_stop lock, priority 255, blocks every velocity input while it is true).

The ROS 2 side is `bus.ros2`: one `Ros2Context` (a Zenoh session joined the way an rmw_zenoh node joins: the
router of [ros2], $ROS_DOMAIN_ID, $ZENOH_CONFIG_OVERRIDE) and one node `/<ns>/blightscout_base`, so `ros2 node
list` on the robot shows it and `ros2 topic echo /<ns>/cmd_vel` shows what it sends.

Drive-to-pose, `[mobile_base] drive = "cmd_vel"` (the default): drivers/base_controller.py (straight line with
heading and cross-track correction, velocity ramp within the configured limits; every command checked against
the limits before it is sent).

`drive = "nav2"`, where the robot runs Nav2: the goal goes to Nav2's `/<ns>/navigate_to_pose` action
(nav2_msgs/action/NavigateToPose, bus.ros2.actions: send_goal, then get_result, feedback and status) in
`nav2_frame`; connect() also waits for the action's servers. Each call has a deadline (send_goal and cancel:
nav2_call_timeout_s; the result: the drive's deadline). The driver keeps its own checks while Nav2 drives and
cancels the goal (then sends zero velocity) on stop() (the interlock's too), Ctrl-C, an e-stop, stale odometry
or e-stop state, the deadline, or odometry faster than the configured limits; Nav2's SUCCEEDED is the
success (Nav2's own goal tolerance), its ABORTED/CANCELED or a rejection is NAV_FAILED.

Deadlines: odometry and e-stop staleness and the stall timer are measured on `clock`: wall time
(drivers.run_clock.WALL_CLOCK, the default and the real robot's), or for the SIMULATED Husky a `RunClock` that
counts only time this process was able to run, so a driver descheduled on a busy machine waits for the queued
odometry instead of faulting, while a real silence still trips after odom_timeout_s (docs/base.md, "Deadlines
under load"). The control period and drive_to's deadline are wall time in both.

SIMULATED lockstep (`lockstep`, only with mocks/fake_husky.py's lockstep: blightscout/mobile_base.py): after each
command of a cmd_vel drive the driver waits for the fake's odometry answer to it (stamped after the command) before
computing the next (odometry stamped with the command's stamp + 1 ns), so a drive's path and rest pose do not
depend on a busy machine's scheduling.

Thread model: subscription callbacks (Zenoh's thread) update the newest odometry and e-stop state under a
lock; `drive_to` runs its control loop in the caller's thread on absolute-time deadlines; `stop()` may come
from any thread (it sends zero velocity at once and wakes the loop).
"""
from __future__ import annotations

import dataclasses
import logging
import math
import threading
import time
from collections.abc import Callable
from typing import Any

from bus.ros2 import DEFAULT_QOS, SENSOR_QOS, Ros2Config, Ros2Context
from bus.ros2 import actions
from bus.ros2.services import ServiceError
from drivers.arm import FaultListeners
from drivers.base import (BaseConfig, BaseConnectionError, BaseFault, BaseFaultError, BasePose, BaseState,
                          DriveResult, GoalRejected, wrap_angle)
from drivers.base_controller import Command, GoalLine, check_command, check_goal, control, limit_command
from drivers.run_clock import WALL_CLOCK, RunClock, WallClock

log = logging.getLogger(__name__)

#: faults that latch (drive_to refuses until clear_faults); a deadline, a stop or the interlock do not
LATCHING = (BaseFault.EMERGENCY_STOP, BaseFault.ODOM_STALE, BaseFault.ESTOP_STALE, BaseFault.STALLED)
_STALL_MIN_V, _STALL_MIN_W = 0.05, 0.1          # commanded at least this much counts as "asked to move"
_STALL_MOVE_M, _STALL_MOVE_RAD = 0.01, 0.02     # odometry moved less than this: no progress
_SETTLE_TIMEOUT_S = 1.0                         # after reaching a goal, wait this long at most for rest
NODE_NAME = "blightscout_base"
NAV2_ACTION_TYPE = "nav2_msgs/action/NavigateToPose"
_NAV2_FAULT_GRACE_S = 0.3      # after Nav2 aborts, wait (estop_timeout_s, at most 1 s; else this) for the platform
                               # fault that may have caused it
_NAV2_SPEED_MARGIN = 1.1        # odometry over 1.1 x the configured speed limits (+ noise): the goal is canceled


def stamp_to_ns(stamp: Any) -> int:
    """builtin_interfaces/Time -> integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_to_stamp(ns: int) -> dict:
    """Integer nanoseconds -> a builtin_interfaces/Time dict (for bus.ros2.types.build)."""
    return {"sec": int(ns // 1_000_000_000), "nanosec": int(ns % 1_000_000_000)}


def yaw_of(q: Any) -> float:
    """Yaw (rad) of a geometry_msgs/Quaternion (rotation about z; roll/pitch ignored, the base is planar)."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def twist_fields(type_name: str, v: float, w: float, stamp_ns: int, frame_id: str = "base_link") -> dict:
    """A Twist or TwistStamped (as a dict for bus.ros2) with linear.x = v (m/s), angular.z = w (rad/s)."""
    twist = {"linear": {"x": float(v)}, "angular": {"z": float(w)}}
    if type_name.endswith("/Twist"):
        return twist
    return {"header": {"stamp": ns_to_stamp(stamp_ns), "frame_id": frame_id}, "twist": twist}


def nav2_goal_fields(goal: BasePose, frame_id: str, stamp_ns: int) -> dict:
    """A nav2_msgs/action/NavigateToPose_Goal (a dict for bus.ros2): the planar pose in `frame_id`, the default
    behavior tree."""
    return {"pose": {"header": {"stamp": ns_to_stamp(stamp_ns), "frame_id": frame_id},
                     "pose": {"position": {"x": float(goal.x), "y": float(goal.y)},
                              "orientation": {"z": math.sin(goal.yaw / 2.0), "w": math.cos(goal.yaw / 2.0)}}},
            "behavior_tree": ""}


def ros2_context_opener(ros2: Ros2Config, namespace: str, distro: str = "") -> Callable[[], Ros2Context]:
    """A factory of the driver's ROS 2 context: `ros2` (router, domain, environment) in the base's namespace,
    with the base's ROS 2 distribution ([mobile_base] ros_distro; empty: [ros2] distro)."""
    def open_context() -> Ros2Context:
        return Ros2Context(dataclasses.replace(ros2, namespace=namespace, distro=distro or ros2.distro))
    return open_context


class HuskyBase:
    """The Husky A200 over ROS 2 topics (module docstring). `ros2`: how to join the robot's ROS 2 graph ([ros2]:
    router, domain); `open_context` overrides it (a test's loopback context). connect() opens the context,
    disconnect() closes it. `clock`: what the staleness deadlines count (module docstring; default wall time)."""

    driver_name = "husky"

    def __init__(self, cfg: BaseConfig, ros2: Ros2Config | None = None,
                 open_context: Callable[[], Ros2Context] | None = None,
                 clock: WallClock | RunClock | None = None, lockstep: bool = False):
        self.cfg = cfg
        self.clock = clock or WALL_CLOCK
        self.lockstep = bool(lockstep)  # SIMULATED only: wait for each command's odometry answer (module docstring)
        self.ros2 = ros2 or Ros2Config()
        self._open_context = open_context or ros2_context_opener(self.ros2, cfg.namespace, cfg.ros_distro)
        self._ctx: Ros2Context | None = None
        self._topics: Any = None        # the node while connected (None: not connected)
        self._cmd_pub: Any = None
        self._nav: actions.ActionClient | None = None
        self._lock = threading.Lock()
        self._pose: BasePose | None = None
        self._v = self._w = 0.0
        self._odom_mono = -math.inf
        self._odom_count = 0
        self._awaited_ns = self._answered_ns = -2   # SIMULATED lockstep: the command awaited / answered
        self._estop: bool | None = None
        self._estop_mono = -math.inf
        self._fault: BaseFault | None = None
        self._moving = False
        self._tracking = False          # integrating the distance odometry moves (a drive and its settling)
        self._travelled = 0.0
        self._last_drive_pose: BasePose | None = None
        self._stop_request: BaseFault | None = None
        self._wake = threading.Event()
        self._drive_lock = threading.Lock()
        self._commanded = False         # a command went out on this connection (disconnect then sends zero)
        self.fault_listeners = FaultListeners()

    # ------------------------------------------------------------------ lifecycle
    def connect(self) -> None:
        """Join the ROS 2 graph and wait (connect_timeout_s) for the first odometry and e-stop state."""
        if self._topics is not None:
            return
        try:
            ctx = self._open_context()
        except Exception as e:  # noqa: BLE001 - a bad session config: one line
            raise BaseConnectionError(f"base {self.cfg.namespace}: cannot join ROS 2: {e}") from None
        self.clock.start()
        try:
            node = ctx.node(NODE_NAME, namespace="/" + self.cfg.namespace)
            self._cmd_pub = node.publisher(self.cfg.cmd_vel_topic, self.cfg.cmd_vel_type_name, DEFAULT_QOS)
            node.subscription(self.cfg.odom_topic_name, "nav_msgs/msg/Odometry", self._on_odom, DEFAULT_QOS)
            node.subscription(self.cfg.estop_topic, "std_msgs/msg/Bool", self._on_estop, SENSOR_QOS)
            if self.cfg.drive == "nav2":
                self._nav = actions.ActionClient(node, self.cfg.nav2_action, NAV2_ACTION_TYPE)
            self._ctx, self._topics = ctx, node
            if not self._wait_for(lambda: self._odom_count > 0, self.cfg.connect_timeout_s):
                raise BaseConnectionError(
                    f"base {self.cfg.namespace}: no odometry on {self.cfg.odom_topic_name} within "
                    f"{self.cfg.connect_timeout_s:g} s (platform off, wrong namespace or ROS_DOMAIN_ID, no router?)")
            if self.cfg.estop_timeout_s > 0 and not self._wait_for(lambda: self._estop is not None,
                                                                   self.cfg.connect_timeout_s):
                raise BaseConnectionError(
                    f"base {self.cfg.namespace}: odometry but no e-stop state on {self.cfg.estop_topic} within "
                    f"{self.cfg.connect_timeout_s:g} s ([mobile_base] estop_timeout_s = 0 if the platform has none)")
            if self._nav is not None and not self._nav.wait_for_server(self.cfg.nav2_call_timeout_s):
                raise BaseConnectionError(
                    f"base {self.cfg.namespace}: no Nav2 action server on /{self.cfg.namespace}/"
                    f"{self.cfg.nav2_action.strip('/')} within {self.cfg.nav2_call_timeout_s:g} s (Nav2 not "
                    f"running? [mobile_base] drive = \"cmd_vel\" drives without it)")
        except BaseException:
            self._ctx = self._topics = self._cmd_pub = self._nav = None
            ctx.close()
            self.clock.close()
            raise
        log.info("base %s connected (odometry on %s, cmd_vel %s, domain %d%s)", self.cfg.namespace,
                 self.cfg.odom_topic_name, self.cfg.cmd_vel_type, ctx.domain_id,
                 "; SIMULATED: staleness counted on this process's run time" if self.clock.simulated else "")

    def disconnect(self) -> None:
        """Zero velocity, end a running drive, leave the ROS 2 graph."""
        ctx, pub = self._ctx, self._cmd_pub
        if ctx is None:
            return
        self._stop_request = BaseFault.STOP_REQUESTED
        self._wake.set()
        if self._commanded:   # a driver that never commanded (doctor) leaves the platform's input alone
            try:
                self._send(0.0, 0.0, pub=pub)
            except Exception:  # noqa: BLE001 - the link may be gone: the platform stops 0.5 s after the last one
                log.debug("base: final zero command failed", exc_info=True)
        with self._drive_lock:      # a running drive ends (its zero command) before the session closes
            self._topics = None
            self._ctx = self._cmd_pub = self._nav = None
            self._commanded = False
            ctx.close()
        self.clock.close()
        if self.clock.simulated and getattr(self.clock, "gaps", 0):
            log.info("base %s (SIMULATED): the driver's staleness clock %s", self.cfg.namespace, self.clock.summary())

    def __enter__(self) -> "HuskyBase":
        self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        self.disconnect()

    def add_fault_listener(self, listener) -> None:
        """`listener(BaseFaultError)` is called as each fault latches (from the driving thread)."""
        self.fault_listeners.add(listener)

    # ------------------------------------------------------------------ callbacks
    def _on_odom(self, msg: Any, info: Any = None) -> None:
        p = msg.pose.pose
        pose = BasePose(float(p.position.x), float(p.position.y), yaw_of(p.orientation), stamp_to_ns(msg.header.stamp))
        with self._lock:
            if self._tracking and self._last_drive_pose is not None:
                self._travelled += self._last_drive_pose.distance_to(pose)
                self._last_drive_pose = pose
            self._pose = pose
            self._v, self._w = float(msg.twist.twist.linear.x), float(msg.twist.twist.angular.z)
            self._odom_mono = self.clock.now()
            self._odom_count += 1
            if pose.stamp_ns == self._awaited_ns + 1:   # SIMULATED lockstep: the answer to the awaited command
                self._answered_ns = self._awaited_ns

    def _on_estop(self, msg: Any, info: Any = None) -> None:
        engaged = bool(msg.data)
        with self._lock:
            self._estop = engaged
            self._estop_mono = self.clock.now()
        if engaged and self._moving:
            self._wake.set()

    # ------------------------------------------------------------------ reading
    def _wait_for(self, cond: Callable[[], bool], timeout_s: float, clock: Callable[[], float] = time.monotonic) -> bool:
        end = clock() + timeout_s
        while not cond():
            if clock() >= end:
                return False
            time.sleep(0.01)
        return True

    def state(self) -> BaseState:
        with self._lock:
            return BaseState(pose=self._pose, linear_mps=self._v, angular_rps=self._w, estop=self._estop,
                             fault=self._fault, odom_age_s=self.clock.now() - self._odom_mono, moving=self._moving,
                             connected=self._topics is not None)

    def pose(self, timeout_s: float | None = None) -> BasePose:
        """The newest odometry pose; waits up to `timeout_s` (default odom_timeout_s) for a fresh one."""
        if self._topics is None:
            raise BaseConnectionError(f"base {self.cfg.namespace}: not connected")
        timeout = self.cfg.odom_timeout_s if timeout_s is None else timeout_s
        fresh = lambda: self.clock.now() - self._odom_mono <= self.cfg.odom_timeout_s  # noqa: E731
        if not self._wait_for(fresh, timeout, self.clock.now):
            raise BaseFaultError(BaseFault.ODOM_STALE, f"no odometry on {self.cfg.odom_topic_name} for "
                                 f"{self.clock.now() - self._odom_mono:.2f} s (limit {self.cfg.odom_timeout_s:g} s)")
        with self._lock:
            assert self._pose is not None
            return self._pose

    @property
    def odom_messages(self) -> int:
        """Odometry messages received since the driver was made (a rate check: doctor)."""
        return self._odom_count

    @property
    def fault(self) -> BaseFault | None:
        return self._fault

    def _drive_end_cause(self) -> tuple[BaseFault, str] | None:
        """What ends a drive now (cmd_vel or Nav2), or None: a live fault first, so a fault is named as itself even
        if it also tripped a stop; then a stop request (the caller's or the interlock's)."""
        live = self.live_fault()
        if live is not None:
            return live
        req = self._stop_request
        if req is not None:
            return req, "stopped on request" if req is BaseFault.STOP_REQUESTED else "stopped by the interlock"
        return None

    def live_fault(self) -> tuple[BaseFault, str] | None:
        """A fault condition present now (e-stop engaged, odometry stale, e-stop state stale), else None."""
        st = self.state()
        now = self.clock.now()
        if st.estop:
            return BaseFault.EMERGENCY_STOP, f"e-stop engaged ({self.cfg.estop_topic})"
        if st.odom_age_s > self.cfg.odom_timeout_s:
            return BaseFault.ODOM_STALE, (f"no odometry on {self.cfg.odom_topic_name} for {st.odom_age_s:.2f} s "
                                          f"(limit {self.cfg.odom_timeout_s:g} s)")
        if self.cfg.estop_timeout_s > 0 and now - self._estop_mono > self.cfg.estop_timeout_s:
            return BaseFault.ESTOP_STALE, (f"no e-stop state on {self.cfg.estop_topic} for "
                                           f"{now - self._estop_mono:.2f} s (limit {self.cfg.estop_timeout_s:g} s)")
        return None

    # ------------------------------------------------------------------ commanding
    def _send(self, v: float, w: float, pub: Any = None) -> int:
        """Publish one velocity command; returns its stamp (this host's time.time_ns() before sending)."""
        stamp = time.time_ns()
        if self.lockstep:
            self._awaited_ns = stamp
        (pub or self._cmd_pub).publish(twist_fields(self.cfg.cmd_vel_type_name, v, w, stamp))
        self._commanded = True
        return stamp

    def _await_answer(self, sent_ns: int) -> None:
        """SIMULATED lockstep: wait (at most odom_timeout_s on the staleness clock, or a stop) for the fake's answer
        to the command sent at `sent_ns` (odometry stamped sent_ns + 1 ns)."""
        self._wait_for(lambda: self._answered_ns == sent_ns or self._stop_request is not None,
                       self.cfg.odom_timeout_s, self.clock.now)

    def stop(self, reason: BaseFault = BaseFault.STOP_REQUESTED) -> None:
        """Zero velocity now; a running drive_to ends with `reason` (STOP_REQUESTED, or INTERLOCK from the
        drivers node)."""
        self._stop_request = reason
        self._wake.set()
        if self._topics is not None:
            try:
                self._send(0.0, 0.0)
            except Exception:  # noqa: BLE001 - link gone: the platform stops on its own after 0.5 s
                log.warning("base: zero command failed", exc_info=True)

    def clear_faults(self) -> None:
        """Unlatch the fault once its cause is gone; raises BaseFaultError while it is still present."""
        live = self.live_fault()
        if live is not None:
            raise BaseFaultError(live[0], f"cannot clear: {live[1]}")
        self._fault = None

    def _latch(self, fault: BaseFault, message: str) -> None:
        if fault in LATCHING and self._fault is None:
            self._fault = fault
            self.fault_listeners.notify(BaseFaultError(fault, message))

    def drive_to(self, goal: BasePose, deadline_s: float) -> DriveResult:
        """Drive to `goal` (odom frame) within `deadline_s` seconds (module docstring, base_controller)."""
        check_goal(goal, deadline_s)
        if self._topics is None:
            raise BaseConnectionError(f"base {self.cfg.namespace}: not connected")
        if self._fault is not None:
            raise BaseFaultError(self._fault, "latched: clear_faults() once the cause is gone")
        if not self._drive_lock.acquire(blocking=False):
            raise GoalRejected("another drive_to is running")
        try:
            live = self.live_fault()
            if live is not None:
                self._latch(*live)
                raise BaseFaultError(*live)
            return self._drive_nav2(goal, deadline_s) if self.cfg.drive == "nav2" else self._drive(goal, deadline_s)
        finally:
            self._drive_lock.release()

    def _drive(self, goal: BasePose, deadline_s: float) -> DriveResult:
        cfg = self.cfg
        start = self.pose()
        line = GoalLine.between(start, goal)
        period = cfg.period_s
        t0 = time.monotonic()
        deadline = t0 + deadline_s
        prev = Command(0.0, 0.0, "start")
        res = DriveResult(ok=False, start=start)
        stall_ref, stall_t = start, self.clock.now()     # the stall timer counts on the staleness clock
        with self._lock:
            self._stop_request = None
            self._wake.clear()
            self._moving = self._tracking = True
            self._travelled = 0.0
            self._last_drive_pose = start
        k = 0
        try:
            while True:
                cause = self._drive_end_cause()
                if cause is not None:
                    res.fault, res.message = cause
                    break
                try:
                    pose = self.pose(timeout_s=0.0)
                except BaseFaultError as e:     # odometry went stale between the check and the read
                    res.fault, res.message = e.fault, e.message
                    break
                except BaseConnectionError:     # disconnect() during the drive
                    res.fault, res.message = BaseFault.STOP_REQUESTED, "disconnected during the drive"
                    break
                now, run_now = time.monotonic(), self.clock.now()
                cmd = control(pose, goal, line, cfg)
                if cmd.phase == "done":
                    res.ok, res.message = True, "reached"
                    break
                if now > deadline:
                    res.fault = BaseFault.DEADLINE
                    res.message = f"goal not reached within {deadline_s:g} s ({pose.distance_to(goal):.3f} m left)"
                    break
                cmd = limit_command(cmd, prev, period, cfg)
                check_command(cmd, prev, period, cfg)   # the safety net: nothing over the limits is sent
                sent_ns = self._send(cmd.v, cmd.w)
                if self.lockstep:       # SIMULATED: the next command is computed from this one's answer
                    self._await_answer(sent_ns)
                res.commands_sent += 1
                res.max_linear_mps = max(res.max_linear_mps, abs(cmd.v))
                res.max_linear_accel_mps2 = max(res.max_linear_accel_mps2, abs(cmd.v - prev.v) / period)
                # stall: asked to move for stall_timeout_s, odometry did not
                asked = abs(cmd.v) >= _STALL_MIN_V or abs(cmd.w) >= _STALL_MIN_W
                if (not asked or stall_ref.distance_to(pose) >= _STALL_MOVE_M
                        or abs(wrap_angle(pose.yaw - stall_ref.yaw)) >= _STALL_MOVE_RAD):
                    stall_ref, stall_t = pose, run_now
                elif run_now - stall_t > cfg.stall_timeout_s:
                    res.fault = BaseFault.STALLED
                    res.message = (f"commanded {cmd.v:.2f} m/s, {cmd.w:.2f} rad/s for {run_now - stall_t:.1f} s and "
                                   f"odometry moved {stall_ref.distance_to(pose) * 100:.1f} cm")
                    break
                prev = cmd
                k += 1
                wait = t0 + k * period - time.monotonic()
                if wait < -period:      # a long stall of this thread: re-anchor, never a burst of commands
                    t0, k, wait = time.monotonic(), 0, 0.0
                if wait > 0:
                    self._wake.wait(wait)
        finally:   # GoalRejected from check_command propagates, after the zero command
            with self._lock:
                self._moving = False
            try:
                self._send(0.0, 0.0)
            except Exception:  # noqa: BLE001 - link gone: the platform stops 0.5 s after the last command
                log.warning("base: zero command after the drive failed", exc_info=True)
        if res.ok:   # report where the base came to rest (the platform's ramp and the link's latency lag)
            self._wait_for(lambda: abs(self._v) < 0.005 and abs(self._w) < 0.01,
                           min(_SETTLE_TIMEOUT_S, max(deadline - time.monotonic(), 0.0)))
        if res.fault is not None:
            self._latch(res.fault, res.message)
        res = self._finish(res, line, goal, deadline, deadline_s)
        if not res.ok:
            log.warning("base: drive to (%.3f, %.3f, %.3f) ended: %s: %s", goal.x, goal.y, goal.yaw,
                        res.fault.value if res.fault else "?", res.message)
        return res

    def _drive_nav2(self, goal: BasePose, deadline_s: float) -> DriveResult:
        """drive_to through Nav2's navigate_to_pose (module docstring): the goal, then the driver's checks every
        control period until Nav2's result, a fault, a stop or the deadline; any end but Nav2's own result
        cancels the goal."""
        cfg, nav = self.cfg, self._nav
        assert nav is not None
        start = self.pose()
        line = GoalLine.between(start, goal)
        t0 = time.monotonic()
        deadline = t0 + deadline_s
        res = DriveResult(ok=False, start=start)
        with self._lock:
            self._stop_request = None
            self._wake.clear()
            self._moving = self._tracking = True
            self._travelled = 0.0
            self._last_drive_pose = start
        handle: actions.GoalHandle | None = None
        goal_id = actions.new_goal_id()
        ended = False
        v_cap = cfg.max_linear_mps * _NAV2_SPEED_MARGIN + 0.02
        w_cap = cfg.max_angular_rps * _NAV2_SPEED_MARGIN + 0.05
        try:
            try:
                handle = nav.send_goal(nav2_goal_fields(goal, cfg.nav2_frame, time.time_ns()),
                                       min(cfg.nav2_call_timeout_s, deadline_s), goal_id=goal_id)
            except ServiceError as e:
                res.fault, res.message = BaseFault.NAV_FAILED, f"Nav2 send_goal: {e}"
            else:
                if not handle.accepted:
                    res.fault, res.message = BaseFault.NAV_FAILED, "Nav2 rejected the goal"
            if res.fault is None and handle is not None:
                call = nav.request_result(handle, deadline_s + cfg.nav2_call_timeout_s)
                while True:
                    cause = self._drive_end_cause()
                    if cause is not None:
                        res.fault, res.message = cause
                        break
                    st = self.state()
                    if abs(st.linear_mps) > v_cap or abs(st.angular_rps) > w_cap:
                        res.fault = BaseFault.NAV_FAILED
                        res.message = (f"Nav2 drove at {st.linear_mps:.2f} m/s, {st.angular_rps:.2f} rad/s, over the "
                                       f"limits ({cfg.max_linear_mps:g} m/s, {cfg.max_angular_rps:g} rad/s)")
                        break
                    try:
                        r = call.poll()
                    except ServiceError as e:
                        res.fault, res.message = BaseFault.NAV_FAILED, f"Nav2 get_result: {e}"
                        break
                    if r is not None:
                        ended = True
                        if int(r.status) == actions.STATUS_SUCCEEDED:
                            res.ok, res.message = True, "reached (Nav2 SUCCEEDED)"
                        else:
                            # a platform fault that made Nav2 abort is named as itself: its state (the e-stop
                            # at 10 Hz) may arrive a moment after Nav2's result
                            self._wait_for(lambda: self.live_fault() is not None,
                                           min(cfg.estop_timeout_s, 1.0) or _NAV2_FAULT_GRACE_S)
                            live = self.live_fault()
                            res.fault, res.message = live if live is not None else (
                                BaseFault.NAV_FAILED, f"Nav2 {actions.STATUS_NAMES.get(int(r.status), r.status)}: "
                                f"{getattr(r.result, 'error_msg', '')}".rstrip(": "))
                        break
                    if time.monotonic() > deadline:
                        res.fault = BaseFault.DEADLINE
                        left = st.pose.distance_to(goal) if st.pose is not None else math.nan
                        res.message = f"Nav2 did not reach the goal within {deadline_s:g} s ({left:.3f} m left)"
                        break
                    self._wake.wait(cfg.period_s)
        finally:   # also on Ctrl-C (KeyboardInterrupt in the wait): Nav2 must not drive on without us
            with self._lock:
                self._moving = False
            if handle is None and res.fault is None:   # interrupted (Ctrl-C) while Nav2 was deciding on the goal
                handle = actions.GoalHandle(goal_id=goal_id, accepted=True, stamp_ns=0)
            if handle is not None and handle.accepted and not ended:
                try:
                    resp = nav.cancel(handle, cfg.nav2_call_timeout_s)
                    if int(resp.return_code) not in (actions.CANCEL_ERROR_NONE, actions.CANCEL_ERROR_GOAL_TERMINATED):
                        log.warning("base: Nav2 refused to cancel the goal (return code %d)", resp.return_code)
                except Exception:  # noqa: BLE001 - report, then the zero command
                    log.warning("base: canceling the Nav2 goal failed", exc_info=True)
            if handle is not None:
                nav.forget(handle)
            try:
                self._send(0.0, 0.0)
            except Exception:  # noqa: BLE001 - link gone: the platform stops 0.5 s after the last command
                log.warning("base: zero command after the Nav2 goal failed", exc_info=True)
        self._wait_for(lambda: abs(self._v) < 0.005 and abs(self._w) < 0.01,
                       min(_SETTLE_TIMEOUT_S, max(deadline - time.monotonic(), 0.0)) if res.ok else _SETTLE_TIMEOUT_S)
        if res.fault is not None:
            self._latch(res.fault, res.message)
        res = self._finish(res, line, goal, deadline, deadline_s, judge=False)
        if not res.ok:
            log.warning("base: Nav2 drive to (%.3f, %.3f, %.3f) ended: %s: %s", goal.x, goal.y, goal.yaw,
                        res.fault.value if res.fault else "?", res.message)
        return res

    def _finish(self, res: DriveResult, line: GoalLine, goal: BasePose, deadline: float,
                deadline_s: float, judge: bool = True) -> DriveResult:
        """Fill in the final pose, the distance odometry travelled and the errors; with `judge`, a reached goal
        whose rest pose is outside the tolerances becomes NOT_REACHED (Nav2's goals are judged by Nav2)."""
        with self._lock:
            self._tracking = False
            final = self._pose
            res.travelled_m = self._travelled
        res.final = final
        res.duration_s = time.monotonic() - (deadline - deadline_s)
        if final is not None:
            res.along_error_m = line.remaining(final, goal)
            res.cross_error_m = line.cross(final) - line.cross(goal)
            res.yaw_error_rad = wrap_angle(goal.yaw - final.yaw)
            c = self.cfg.controller
            if judge and res.ok and (abs(res.along_error_m) > c.position_tolerance_m
                           or abs(res.yaw_error_rad) > 2 * c.yaw_tolerance_rad):
                res.ok, res.fault = False, BaseFault.NOT_REACHED
                res.message = (f"came to rest {res.along_error_m * 100:+.1f} cm along the line and "
                               f"{res.yaw_error_rad:+.3f} rad from the goal (tolerance "
                               f"{c.position_tolerance_m * 100:.1f} cm, {2 * c.yaw_tolerance_rad:.3f} rad)")
        return res
