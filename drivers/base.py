"""The mobile-base device interface: `Base` protocol, its pose/state/result types, faults and configuration.

Every base implementation (the real `drivers.husky_base.HuskyBase` over ROS 2 / rmw_zenoh; it is also what
drives the SIMULATED `mocks.fake_husky` in simulation) follows this contract:

- `connect()` / `disconnect()` (also a context manager). `connect()` waits at most `connect_timeout_s` for the
  first odometry message (and e-stop state) and fails with one `BaseConnectionError` line otherwise.
- `pose(timeout_s)` -> `BasePose`: the newest odometry pose (x, y, yaw) in the odom frame, with its stamp.
  Odometry older than `odom_timeout_s` (receive time, this host's clock) raises `BaseFaultError(ODOM_STALE)`.
- `state()` -> `BaseState`: pose, measured velocity, e-stop, latched fault, odometry age; never blocks.
- `drive_to(goal, deadline_s)` -> `DriveResult`: blocks until the goal pose is reached, the deadline passes, a
  fault latches or `stop()` is called; the base is stopped (zero velocity sent) in every case but success.
  A goal or a command that breaks the configured limits raises `GoalRejected` BEFORE anything is sent.
  While a fault is latched `drive_to` raises `BaseFaultError` until `clear_faults()`.
- `stop()`: zero velocity at once (never limited by the deceleration limit), aborts a running `drive_to`.
- `clear_faults()`: unlatches a fault whose cause is gone (e-stop released, odometry fresh again).

Frames and units (DESIGN.md "Frames, units, time"): the odom frame of the platform's odometry (REP-105:
x forward at start-up, z up), metres, radians (yaw counter-clockwise from +x, wrapped to (-pi, pi]), m/s,
rad/s; stamps integer nanoseconds (the message's header stamp, and this host's `time.time_ns()` at receipt).
A row loop drives along the row with `drive_to(BasePose(x, y, yaw))` and reads how far odometry moved from
`DriveResult.travelled_m` (and `start`/`final`).
"""
from __future__ import annotations

import enum
import logging
import math
from dataclasses import dataclass, field
from typing import Literal, Protocol, runtime_checkable

log = logging.getLogger(__name__)

#: Clearpath Husky A200 limits in its diff_drive_controller config (clearpath_common jazzy
#: clearpath_control/config/a200/control.yaml; docs/base.md): our limits may not exceed them.
HUSKY_MAX_LINEAR_MPS = 1.0
HUSKY_MAX_LINEAR_ACCEL_MPS2 = 1.0
HUSKY_MAX_ANGULAR_RPS = 1.0
HUSKY_MAX_ANGULAR_ACCEL_RPS2 = 1.0
#: The platform's twist_mux and diff_drive_controller stop the wheels 0.5 s after the last cmd_vel.
HUSKY_CMD_VEL_TIMEOUT_S = 0.5


class BaseFault(str, enum.Enum):
    """Named base faults."""

    EMERGENCY_STOP = "EMERGENCY_STOP"   # the platform's e-stop is engaged (platform/emergency_stop is true)
    ODOM_STALE = "ODOM_STALE"           # no odometry within odom_timeout_s (dropped link, dead EKF)
    ESTOP_STALE = "ESTOP_STALE"         # no e-stop state within estop_timeout_s: cannot know it is released
    STALLED = "STALLED"                 # commanded to move, odometry did not move (stuck wheel, obstacle)
    DEADLINE = "DEADLINE"               # the goal was not reached before the call's deadline
    NOT_REACHED = "NOT_REACHED"         # the base came to rest outside the goal tolerances (overshoot, slip)
    NOT_CONNECTED = "NOT_CONNECTED"     # used before connect(), or after disconnect()
    INTERLOCK = "INTERLOCK"             # stopped by the drivers node's interlock (arm not stowed, arm fault)
    STOP_REQUESTED = "STOP_REQUESTED"   # stop() during a drive (a request, not a failure)
    NAV_FAILED = "NAV_FAILED"           # drive = "nav2": Nav2 rejected or aborted the goal, or did not answer

    @property
    def is_request(self) -> bool:
        """True for the outcome the caller asked for (stop), which latches nothing."""
        return self is BaseFault.STOP_REQUESTED


class BaseError(RuntimeError):
    """Base class of the base's runtime errors."""


class BaseConnectionError(BaseError):
    """The base could not be reached (no odometry from it within the connect timeout) or is not connected."""


class BaseFaultError(BaseError):
    """A named fault of the base."""

    def __init__(self, fault: BaseFault, message: str):
        super().__init__(f"{fault.value}: {message}")
        self.fault = fault
        self.message = message


class GoalRejected(ValueError):
    """A goal or a velocity command was refused BEFORE anything was sent (limits, non-finite values)."""


def wrap_angle(a: float) -> float:
    """a wrapped to (-pi, pi]."""
    a = math.fmod(a + math.pi, 2.0 * math.pi)
    if a <= 0.0:
        a += 2.0 * math.pi
    return a - math.pi


@dataclass(frozen=True)
class BasePose:
    """A planar pose of the base footprint in the odom frame: x, y (m), yaw (rad, CCW from +x); stamp_ns: the
    odometry message's header stamp (0 for a goal)."""

    x: float
    y: float
    yaw: float
    stamp_ns: int = 0

    def distance_to(self, other: "BasePose") -> float:
        """Euclidean distance in the plane (m)."""
        return math.hypot(other.x - self.x, other.y - self.y)

    def ahead(self, distance_m: float) -> "BasePose":
        """The pose `distance_m` ahead along this pose's heading (negative: behind), same yaw: the next stop
        along a row driven straight."""
        return BasePose(self.x + distance_m * math.cos(self.yaw), self.y + distance_m * math.sin(self.yaw),
                        self.yaw)


@dataclass(frozen=True)
class BaseState:
    """One reading of the base: the newest odometry pose (None before the first message), the measured
    velocity from odometry (linear m/s along x of the base, angular rad/s about z), whether the e-stop is
    engaged (None: never heard), the latched fault, the age of the newest odometry (s, this host's receive
    time; inf before the first), whether the driver is commanding motion now."""

    pose: BasePose | None
    linear_mps: float
    angular_rps: float
    estop: bool | None
    fault: BaseFault | None
    odom_age_s: float
    moving: bool
    connected: bool = True

    @property
    def at_rest(self) -> bool:
        """Not commanding motion and odometry reports (almost) no velocity."""
        return not self.moving and abs(self.linear_mps) < 0.02 and abs(self.angular_rps) < 0.05


@dataclass
class DriveResult:
    """Outcome of `Base.drive_to`.

    ok: the goal was reached within the goal tolerances. fault/message: why not. start, final: odometry poses at
    the start and at the end (None if unknown); travelled_m: path length odometry integrated during the drive
    (m); along_error_m / cross_error_m: final position error along / across the goal line (m, + = short of
    the goal / left of it); yaw_error_rad: goal yaw - final yaw; duration_s; commands_sent: cmd_vel messages
    sent; max_linear_mps / max_linear_accel_mps2: the largest commanded speed and change of speed (after the
    limits, which they never exceed).
    """

    ok: bool
    fault: BaseFault | None = None
    message: str = ""
    start: BasePose | None = None
    final: BasePose | None = None
    travelled_m: float = 0.0
    along_error_m: float = 0.0
    cross_error_m: float = 0.0
    yaw_error_rad: float = 0.0
    duration_s: float = 0.0
    commands_sent: int = 0
    max_linear_mps: float = 0.0
    max_linear_accel_mps2: float = 0.0

    def raise_for_fault(self) -> None:
        if not self.ok:
            raise BaseFaultError(self.fault or BaseFault.DEADLINE, self.message)


@runtime_checkable
class Base(Protocol):
    """A planar mobile base driven by velocity commands and observed through odometry (module docstring)."""

    def connect(self) -> None: ...

    def disconnect(self) -> None: ...

    def __enter__(self) -> "Base": ...

    def __exit__(self, *exc: object) -> None: ...

    def pose(self, timeout_s: float | None = None) -> BasePose: ...

    def state(self) -> BaseState: ...

    def drive_to(self, goal: BasePose, deadline_s: float) -> DriveResult: ...

    def stop(self) -> None: ...

    def clear_faults(self) -> None: ...


@dataclass
class BaseControllerConfig:
    """The drive-to-pose controller along the row (TOML section [mobile_base.controller]; drivers/base_controller.py).

    Fields:
      heading_gain: yaw rate per rad of heading error to the wanted heading (1/s).
      cross_gain: the wanted heading turns toward the line by atan(cross_gain * cross-track error) (1/m): the
        base converges onto the line between the start and the goal within about 1 / cross_gain metres.
      approach_gain: near the goal the speed is at most approach_gain x the distance left (1/s).
      align_threshold_rad: before driving, turn in place toward the goal line when the heading differs by more.
      position_tolerance_m: the goal position counts as reached within this distance along the line.
      yaw_tolerance_rad: ... and the final in-place turn ends this close to the goal's yaw. The drive is ok
        when the base comes to rest within position_tolerance_m along the line and 2 x yaw_tolerance_rad.
      min_linear_mps: the smallest forward speed commanded while still short of the goal (a slower
        command would not overcome the wheels' static friction).
    """

    heading_gain: float = 2.0
    cross_gain: float = 5.0
    approach_gain: float = 1.5
    align_threshold_rad: float = 0.35
    position_tolerance_m: float = 0.01
    yaw_tolerance_rad: float = 0.02
    min_linear_mps: float = 0.03

    def __post_init__(self) -> None:
        for name in ("heading_gain", "cross_gain", "approach_gain", "align_threshold_rad", "position_tolerance_m",
                     "yaw_tolerance_rad", "min_linear_mps"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name}: must be a number > 0, got {v}")


@dataclass
class FakeBaseConfig:
    """The SIMULATED Husky started for kind = "fake" (TOML section [mobile_base.fake]; mocks/fake_husky.py).

    Fields:
      odom_scale_error: odometry reports (1 + this) x the distance the wheels turned (wheel radius error).
      odom_yaw_drift_rad_per_m: heading error odometry accumulates per metre driven.
      wheel_slip: the base moves (1 - this) x the distance the wheels turned (odometry does not see it).
      seed: seed of the odometry noise.
      odom_noise_m: standard deviation of white noise on each odometry position (m).
    """

    odom_scale_error: float = 0.0
    odom_yaw_drift_rad_per_m: float = 0.0
    wheel_slip: float = 0.0
    seed: int = 0
    odom_noise_m: float = 0.0

    def __post_init__(self) -> None:
        if not -0.5 < self.odom_scale_error < 0.5:
            raise ValueError(f"odom_scale_error: must be in (-0.5, 0.5), got {self.odom_scale_error}")
        if not 0.0 <= self.wheel_slip < 1.0:
            raise ValueError(f"wheel_slip: must be in [0, 1), got {self.wheel_slip}")
        if self.odom_noise_m < 0:
            raise ValueError(f"odom_noise_m: must be >= 0, got {self.odom_noise_m}")


@dataclass
class BaseConfig:
    """The mobile base (TOML section [mobile_base]).

    Fields:
      kind: "none" (a fixed base, as in the paper), "fake" (the SIMULATED Husky of mocks/fake_husky.py in its own
        process, driven through the real driver) or "husky" (a Clearpath Husky A200 on Clearpath's ROS 2 stack).
      namespace: the platform's ROS namespace (Clearpath: the robot's serial, `a200_0000`); topics are
        /<namespace>/cmd_vel, /<namespace>/platform/odom/filtered, /<namespace>/platform/emergency_stop.
      cmd_vel_type: "TwistStamped" (Clearpath's Jazzy stack) or "Twist" (Humble).
      ros_distro: the robot's ROS 2 distribution for the base's topics: "" ([ros2] distro), "jazzy" or "humble"
        (a Humble robot: Humble's message definitions, and the type hash chunk of every key expression and
        liveliness token is "TypeHashNotSupported", as rmw_zenoh's humble branch announces; docs/base.md).
      odom_topic: the odometry topic under the namespace (the EKF's output; "platform/odom" is the wheels only).
      max_linear_mps, max_linear_accel_mps2: forward/backward speed and acceleration limits of every command
        (at most the Husky controller's own 1.0 m/s and 1.0 m/s^2).
      max_angular_rps, max_angular_accel_rps2: yaw rate and yaw acceleration limits (at most 1.0 rad/s, 1.0 rad/s^2).
      control_rate_hz: cmd_vel rate while driving (the platform stops 0.5 s after the last command: >= 5 Hz).
      odom_timeout_s: odometry older than this (receive time) is stale: the base is stopped (ODOM_STALE).
      estop_timeout_s: no e-stop state for this long while driving stops the base (ESTOP_STALE); 0 = the
        e-stop topic is optional (a platform that does not publish it).
      connect_timeout_s: connect() waits this long for the first odometry message.
      stall_timeout_s: commanding >= 0.05 m/s (or 0.1 rad/s) and odometry moved < 1 cm (0.02 rad) in this
        long: STALLED.
      stow_q_deg: the arm's stow pose (deg, joints 1-6): the base moves only with the arm here and not moving.
      stow_tolerance_deg: max joint distance from the stow pose that counts as stowed.
      drive: how drive_to moves the base: "cmd_vel" (the default: our straight-line controller on the
        platform's cmd_vel) or "nav2" (a goal to Nav2's navigate_to_pose action, where the robot runs Nav2:
        Nav2 plans and commands the velocity; the driver still stops it, by canceling the goal, on stop(),
        Ctrl-C, an e-stop, stale odometry, the deadline or Nav2 driving faster than max_linear_mps).
      nav2_action: the NavigateToPose action's name under the namespace (/<namespace>/navigate_to_pose).
      nav2_frame: the frame_id of the goals sent to Nav2 (drive_to's goals are odometry poses: "odom").
      nav2_call_timeout_s: deadline of each send_goal / cancel_goal call, and of the server's appearance at
        connect().
      controller: see BaseControllerConfig. fake: see FakeBaseConfig.
    """

    kind: Literal["none", "fake", "husky"] = "none"
    namespace: str = "a200_0000"
    cmd_vel_type: Literal["TwistStamped", "Twist"] = "TwistStamped"
    ros_distro: Literal["", "jazzy", "humble"] = ""
    odom_topic: str = "platform/odom/filtered"
    max_linear_mps: float = 0.5
    max_linear_accel_mps2: float = 0.5
    max_angular_rps: float = 0.5
    max_angular_accel_rps2: float = 1.0
    control_rate_hz: float = 20.0
    odom_timeout_s: float = 0.5
    estop_timeout_s: float = 1.0
    connect_timeout_s: float = 5.0
    stall_timeout_s: float = 1.5
    stow_q_deg: list[float] = field(default_factory=lambda: [0.0, -45.0, -45.0, 0.0, 0.0, 90.0])
    stow_tolerance_deg: float = 2.0
    drive: Literal["cmd_vel", "nav2"] = "cmd_vel"
    nav2_action: str = "navigate_to_pose"
    nav2_frame: str = "odom"
    nav2_call_timeout_s: float = 5.0
    controller: BaseControllerConfig = field(default_factory=BaseControllerConfig)
    fake: FakeBaseConfig = field(default_factory=FakeBaseConfig)

    def __post_init__(self) -> None:
        ns = self.namespace.strip("/")
        if not ns or not all(part and (part[0].isalpha() or part[0] == "_")
                             and all(c.isalnum() or c == "_" for c in part) for part in ns.split("/")):
            raise ValueError(f"namespace: must be a ROS name like a200_0000, got {self.namespace!r}")
        self.namespace = ns
        if self.drive not in ("cmd_vel", "nav2"):
            raise ValueError(f"drive: \"cmd_vel\" or \"nav2\", got {self.drive!r}")
        if not self.nav2_action.strip("/") or not self.nav2_frame or not self.nav2_call_timeout_s > 0:
            raise ValueError("nav2_action, nav2_frame: non-empty names; nav2_call_timeout_s: > 0 "
                             f"(got {self.nav2_action!r}, {self.nav2_frame!r}, {self.nav2_call_timeout_s})")
        if self.ros_distro not in ("", "jazzy", "humble"):
            raise ValueError(f"ros_distro: one of jazzy, humble (empty: [ros2] distro), got {self.ros_distro!r}")
        for name, cap in (("max_linear_mps", HUSKY_MAX_LINEAR_MPS),
                          ("max_linear_accel_mps2", HUSKY_MAX_LINEAR_ACCEL_MPS2),
                          ("max_angular_rps", HUSKY_MAX_ANGULAR_RPS),
                          ("max_angular_accel_rps2", HUSKY_MAX_ANGULAR_ACCEL_RPS2)):
            v = getattr(self, name)
            if not 0.0 < v <= cap:
                raise ValueError(f"{name}: must be in (0, {cap}] (the Husky A200 controller's limit), got {v}")
        if not 1.0 / HUSKY_CMD_VEL_TIMEOUT_S * 2.5 <= self.control_rate_hz <= 100.0:
            raise ValueError(f"control_rate_hz: must be in [5, 100] (the platform stops {HUSKY_CMD_VEL_TIMEOUT_S} s"
                             f" after the last command), got {self.control_rate_hz}")
        for name in ("odom_timeout_s", "connect_timeout_s", "stall_timeout_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: must be > 0, got {getattr(self, name)}")
        if self.estop_timeout_s < 0:
            raise ValueError(f"estop_timeout_s: must be >= 0 (0 = optional), got {self.estop_timeout_s}")
        if len(self.stow_q_deg) != 6:
            raise ValueError(f"stow_q_deg: must have 6 joint angles (deg), got {len(self.stow_q_deg)}")
        if not 0 < self.stow_tolerance_deg <= 10:
            raise ValueError(f"stow_tolerance_deg: must be in (0, 10], got {self.stow_tolerance_deg}")

    @property
    def period_s(self) -> float:
        return 1.0 / self.control_rate_hz

    def topic(self, name: str) -> str:
        """The fully qualified ROS topic `/<namespace>/<name>`."""
        return f"/{self.namespace}/{name.strip('/')}"

    @property
    def cmd_vel_topic(self) -> str:
        return self.topic("cmd_vel")

    @property
    def cmd_vel_type_name(self) -> str:
        return f"geometry_msgs/msg/{self.cmd_vel_type}"

    @property
    def odom_topic_name(self) -> str:
        return self.topic(self.odom_topic)

    @property
    def estop_topic(self) -> str:
        return self.topic("platform/emergency_stop")
