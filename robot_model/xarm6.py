"""UFACTORY xArm6 constants: joint names, joint origins, joint limits, home configuration.

Sources (see shared/reference/DRIVERS.md §3 and UPSTREAM.md §5.3):
- joint origins: `xArm-Developer/xarm_ros` `xarm_description/config/kinematics/default/
  xarm6_default_kinematics.yaml` and `xarm6.urdf.xacro`, with pi/2 written exactly (the yaml's 1.5708
  makes FK differ from UFACTORY's modified-DH table by up to 1.4e-5 m);
- the modified-DH table from UFACTORY's "Kinematic and Dynamic Parameters of xArm 6";
- position limits: the SDK's `XCONF.Robot.JOINT_LIMITS` for xArm6 (axis 6): the type-6 table (identical to
  the URDF xacro) and the narrower table of arms with serial numbers from the 1305 series on
  (`XARM6_X4_1305`; the SDK picks it when 1305 <= int(SN[2:6]) < 8500). `limits_for_serial` picks the
  table the way the SDK does; with no arm connected (planning, dry runs, reachability) the narrowest known
  table (`XARM6_LIMITS`, the intersection of both) is used, so a plan is valid on either series;
- velocity limit: the URDF (3.14 rad/s); acceleration and jerk: the SDK defaults
  (`_max_joint_acc` = 20 rad/s^2, `_joint_jerk` = 20 rad/s^3).

Every joint rotates about its local z axis. Lengths in metres, angles in radians.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

PI_2 = math.pi / 2.0

N_JOINTS = 6
JOINT_NAMES: tuple[str, ...] = ("joint1", "joint2", "joint3", "joint4", "joint5", "joint6")
LINK_NAMES: tuple[str, ...] = ("link_base", "link1", "link2", "link3", "link4", "link5", "link6")
#: The flange frame (UFACTORY's `link_eef` equals `link6`).
FLANGE_LINK = "link6"

#: Joint origin of joint i in its parent link frame: (xyz m, rpy rad), URDF convention
#: (T = Trans(xyz) * Rz(yaw) * Ry(pitch) * Rx(roll)).
JOINT_ORIGINS: tuple[tuple[tuple[float, float, float], tuple[float, float, float]], ...] = (
    ((0.0, 0.0, 0.267), (0.0, 0.0, 0.0)),
    ((0.0, 0.0, 0.0), (-PI_2, 0.0, 0.0)),
    ((0.0535, -0.2845, 0.0), (0.0, 0.0, 0.0)),
    ((0.0775, 0.3425, 0.0), (-PI_2, 0.0, 0.0)),
    ((0.0, 0.0, 0.0), (PI_2, 0.0, 0.0)),
    ((0.076, 0.097, 0.0), (-PI_2, 0.0, 0.0)),
)

#: UFACTORY modified-DH table (Craig convention): rows (alpha rad, a m, d m, theta_offset rad),
#: T_{i-1,i} = Rx(alpha) * Tx(a) * Rz(theta + offset) * Tz(d).
_A2 = math.hypot(0.2845, 0.0535)
_T2 = math.atan(0.2845 / 0.0535)
MDH_TABLE: tuple[tuple[float, float, float, float], ...] = (
    (0.0, 0.0, 0.267, 0.0),
    (-PI_2, 0.0, 0.0, -_T2),
    (0.0, _A2, 0.0, _T2),
    (-PI_2, 0.0775, 0.3425, 0.0),
    (PI_2, 0.0, 0.0, 0.0),
    (-PI_2, 0.076, 0.097, 0.0),
)

#: Position limits (rad) of the type-6 xArm6 (SDK `XCONF.Robot.JOINT_LIMITS[6][6]`, XARM6_X4 = URDF xacro).
XARM6_TYPE6_LOWER = np.array([-2 * math.pi, -2.059488, -3.92699, -2 * math.pi, -1.692969, -2 * math.pi])
XARM6_TYPE6_UPPER = np.array([2 * math.pi, 2.094395, 0.191986, 2 * math.pi, math.pi, 2 * math.pi])
#: Position limits (rad) of xArm6 units with serial numbers from the 1305 series on (SDK XARM6_X4_1305).
XARM6_1305_LOWER = np.array([-2 * math.pi, -2.042035, -3.822271, -2 * math.pi, -1.692969, -2 * math.pi])
XARM6_1305_UPPER = np.array([2 * math.pi, 2.024581, 0.174532, 2 * math.pi, math.pi, 2 * math.pi])
#: The narrowest known xArm6 position limits: the intersection of every table above (used with no arm connected).
JOINT_LOWER = np.maximum(XARM6_TYPE6_LOWER, XARM6_1305_LOWER)
JOINT_UPPER = np.minimum(XARM6_TYPE6_UPPER, XARM6_1305_UPPER)
#: Velocity limit (rad/s), URDF.
JOINT_VELOCITY_LIMIT = np.full(6, 3.14)
#: Acceleration limit (rad/s^2), SDK default `_max_joint_acc`.
JOINT_ACCELERATION_LIMIT = np.full(6, 20.0)
#: Jerk limit (rad/s^3), SDK default `_joint_jerk`.
JOINT_JERK_LIMIT = np.full(6, 20.0)
#: Effort limits (N m), URDF (informational).
JOINT_EFFORT_LIMIT = np.array([50.0, 50.0, 32.0, 32.0, 32.0, 20.0])

#: The paper's home configuration [0, -45, -45, 0, 0, 90] deg (camera looking along -y of the footprint).
HOME_Q = np.deg2rad(np.array([0.0, -45.0, -45.0, 0.0, 0.0, 90.0]))

#: The known flange pose at q = 0 in the arm base frame: (0.207, 0, 0.112) m, R = diag(1, -1, -1).
ZERO_FLANGE_POSITION = np.array([0.207, 0.0, 0.112])

#: The paper's 9 hand-picked IK hint configurations (UPSTREAM.md §3.4), degrees -> rad. The 7th is listed
#: twice in the paper's code; it is kept once here.
IK_HINTS_Q = np.deg2rad(np.array([
    [-42, -8, -119, 57, 54, 48],
    [42, -8, -119, 57, 54, 132],
    [-38, -35, -53, 92, 38, -3],
    [38, -34, -54, -92, 38, 183],
    [-50, 27, -31, 130, 87, -87],
    [50, 27, -31, 230, 87, -93],
    [-56, 97, -92, 124, 93, -94],
    [56, 97, -91, 230, 93, -85],
], dtype=float))


class JointLimitError(ValueError):
    """A joint configuration or trajectory sample is outside the limits."""


@dataclass(frozen=True)
class JointLimits:
    """Per-joint limits of a 6-DoF arm. Arrays of shape (6,); rad, rad/s, rad/s^2, rad/s^3."""

    lower: np.ndarray = field(default_factory=lambda: JOINT_LOWER.copy())
    upper: np.ndarray = field(default_factory=lambda: JOINT_UPPER.copy())
    velocity: np.ndarray = field(default_factory=lambda: JOINT_VELOCITY_LIMIT.copy())
    acceleration: np.ndarray = field(default_factory=lambda: JOINT_ACCELERATION_LIMIT.copy())
    jerk: np.ndarray = field(default_factory=lambda: JOINT_JERK_LIMIT.copy())

    def __post_init__(self) -> None:
        for name in ("lower", "upper", "velocity", "acceleration", "jerk"):
            arr = np.asarray(getattr(self, name), dtype=float).reshape(-1)
            if arr.shape != (N_JOINTS,):
                raise ValueError(f"{name}: must have {N_JOINTS} values, got {arr.shape}")
            object.__setattr__(self, name, arr)
        if np.any(self.lower >= self.upper):
            raise ValueError(f"lower: must be < upper per joint, got lower={self.lower}, upper={self.upper}")
        for name in ("velocity", "acceleration", "jerk"):
            if np.any(getattr(self, name) <= 0):
                raise ValueError(f"{name}: must be > 0, got {getattr(self, name)}")

    def scaled(self, velocity_scale: float = 1.0, acceleration_scale: float = 1.0,
               jerk_scale: float = 1.0) -> "JointLimits":
        """The same position limits with velocity/acceleration/jerk multiplied by scales in (0, 1]."""
        for n, s in (("velocity_scale", velocity_scale), ("acceleration_scale", acceleration_scale),
                     ("jerk_scale", jerk_scale)):
            if not 0.0 < s <= 1.0:
                raise ValueError(f"{n}: must be in (0, 1], got {s}")
        return JointLimits(self.lower, self.upper, self.velocity * velocity_scale,
                           self.acceleration * acceleration_scale, self.jerk * jerk_scale)

    def within(self, q: np.ndarray, tol: float = 0.0) -> bool:
        """True if every joint of q (6,) is inside [lower - tol, upper + tol]."""
        q = np.asarray(q, dtype=float)
        return bool(np.all(q >= self.lower - tol) and np.all(q <= self.upper + tol))

    def check_position(self, q: np.ndarray, tol: float = 1e-9, what: str = "q") -> None:
        """Raise JointLimitError naming the first joint of q outside its position limits."""
        q = np.asarray(q, dtype=float).reshape(-1)
        if q.shape != (N_JOINTS,):
            raise JointLimitError(f"{what}: must have {N_JOINTS} joints, got shape {q.shape}")
        if not np.all(np.isfinite(q)):
            raise JointLimitError(f"{what}: must be finite, got {q.tolist()}")
        for i in range(N_JOINTS):
            if q[i] < self.lower[i] - tol or q[i] > self.upper[i] + tol:
                raise JointLimitError(
                    f"{what}: {JOINT_NAMES[i]} = {q[i]:.6f} rad is outside "
                    f"[{self.lower[i]:.6f}, {self.upper[i]:.6f}]")

    def clip(self, q: np.ndarray) -> np.ndarray:
        """q clipped into the position limits."""
        return np.clip(np.asarray(q, dtype=float), self.lower, self.upper)


#: The narrowest known xArm6 limits (every series accepts them): planning, dry runs, reachability, and the
#: driver before it knows which arm it talks to.
XARM6_LIMITS = JointLimits()

#: Limit table names -> position limits (lower, upper), rad. The names say where each table comes from.
LIMIT_TABLES: dict[str, tuple[np.ndarray, np.ndarray]] = {
    "xarm6-type6": (XARM6_TYPE6_LOWER, XARM6_TYPE6_UPPER),
    "xarm6-sn1305": (XARM6_1305_LOWER, XARM6_1305_UPPER),
    "xarm6-narrowest": (JOINT_LOWER, JOINT_UPPER),
}


def limit_table_for_serial(serial: str | None) -> str:
    """The name of the limit table the xArm SDK applies to an xArm6 with serial number `serial`.

    Same rule as the SDK 1.18.4 (`x3/xarm.py: _is_out_of_joint_range`): serial characters [2:6] read as a
    number n; 1305 <= n < 8500 selects the 1305-series table, anything else the type-6 table. An empty serial
    (unknown) gives the narrowest known table. Raises ValueError for a serial whose characters [2:6] are not
    digits (the SDK itself would crash on it with ValueError mid-stream)."""
    if not serial:
        return "xarm6-narrowest"
    digits = serial[2:6]
    if not digits.isdigit():
        raise ValueError(f"serial number {serial!r}: characters 3-6 must be digits (the xArm SDK reads the "
                         f"arm series from them)")
    return "xarm6-sn1305" if 1305 <= int(digits) < 8500 else "xarm6-type6"


def limits_for_table(name: str, base: JointLimits | None = None) -> JointLimits:
    """`base` (default XARM6_LIMITS: velocity/acceleration/jerk) with the position limits of table `name`."""
    base = base or XARM6_LIMITS
    lower, upper = LIMIT_TABLES[name]
    return JointLimits(lower, upper, base.velocity, base.acceleration, base.jerk)


def intersect_limits(a: JointLimits, b: JointLimits) -> JointLimits:
    """Per joint the narrower of two limit sets (position range intersected, rates the smaller)."""
    return JointLimits(np.maximum(a.lower, b.lower), np.minimum(a.upper, b.upper),
                       np.minimum(a.velocity, b.velocity), np.minimum(a.acceleration, b.acceleration),
                       np.minimum(a.jerk, b.jerk))


def mdh_fk(q: np.ndarray) -> np.ndarray:
    """Flange pose T_base_flange (4x4) from UFACTORY's modified-DH table, independent of the URDF.

    Used as the reference the pinocchio model is tested against. q: (6,) rad. Metres.
    """
    q = np.asarray(q, dtype=float)
    T = np.eye(4)
    for (alpha, a, d, off), qi in zip(MDH_TABLE, q):
        ca, sa = math.cos(alpha), math.sin(alpha)
        ct, st = math.cos(qi + off), math.sin(qi + off)
        Ti = np.array([
            [ct, -st, 0.0, a],
            [st * ca, ct * ca, -sa, -sa * d],
            [st * sa, ct * sa, ca, ca * d],
            [0.0, 0.0, 0.0, 1.0],
        ])
        T = T @ Ti
    return T
