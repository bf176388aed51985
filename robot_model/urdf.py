"""The robot's URDF, written from the constants (xarm6.py), the mounts (RobotConfig) and the capsules.

Tree: base_footprint -> (fixed, base mount) link_base -> joint1..joint6 -> link6 (flange)
-> (fixed, camera mount) camera_left_optical_frame, camera_right_optical_frame.
Collision/visual geometry is primitive: each capsule is a cylinder plus two end spheres; the mobile base
and riser are boxes on base_footprint.
"""
from __future__ import annotations

import math
from pathlib import Path
from xml.sax.saxutils import escape

import numpy as np

from robot_model import xarm6
from robot_model.config import RobotConfig
from robot_model.geometry import ARM_CAPSULES

ROOT_LINK = "base_footprint"
ARM_BASE_LINK = "link_base"
CAMERA_LEFT_FRAME = "camera_left_optical_frame"
CAMERA_RIGHT_FRAME = "camera_right_optical_frame"


#: Significant digits of every number in a written URDF. The last digits of computed values (an acos, a
#: norm) differ between CPUs' floating-point paths; 9 digits (nanometres, nanoradians) are far below any
#: tolerance of the robot and make the file identical on every machine.
URDF_DIGITS = 9


def _num(x, digits: int | None) -> str:
    """One number as URDF text: ``digits`` significant digits with -0 and round-off noise (< 1e-12) written
    as 0; ``digits=None`` writes the exact shortest round-trip repr (for the in-memory kinematic model)."""
    x = float(x)
    if digits is None:
        return repr(x)
    if abs(x) < 1e-12:
        return "0"
    return f"{x:.{digits}g}"


def _nums(v, digits: int | None) -> str:
    return " ".join(_num(x, digits) for x in v)


def _cylinder_origin(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, tuple[float, float, float], float]:
    """Midpoint, rpy turning z onto b - a, and length of the segment a..b."""
    d = b - a
    length = float(np.linalg.norm(d))
    mid = (a + b) / 2
    if length < 1e-12:
        return mid, (0.0, 0.0, 0.0), 0.0
    u = d / length
    # z -> u: rotate about y by pitch then about z by yaw (roll 0)
    pitch = math.acos(max(-1.0, min(1.0, u[2])))
    yaw = math.atan2(u[1], u[0])
    return mid, (0.0, pitch, yaw), length


def _geometry_block(tag: str, xyz, rpy, geom: str, digits: int | None) -> str:
    return (f'    <{tag}>\n      <origin xyz="{_nums(xyz, digits)}" rpy="{_nums(rpy, digits)}"/>\n'
            f'      <geometry>{geom}</geometry>\n    </{tag}>\n')


def _link(name: str, shapes: list[tuple[tuple, tuple, str]], digits: int | None) -> str:
    body = "".join(_geometry_block(tag, xyz, rpy, g, digits)
                   for xyz, rpy, g in shapes for tag in ("visual", "collision"))
    return f'  <link name="{escape(name)}">\n{body}  </link>\n'


def build_urdf(cfg: RobotConfig | None = None, robot_name: str = "blightscout_xarm6",
               digits: int | None = URDF_DIGITS) -> str:
    """The URDF XML string of the robot for a RobotConfig (defaults: the paper's robot).

    Numbers (metres, radians, N m, rad/s) have ``digits`` significant digits (URDF_DIGITS: the same text on
    every CPU); ``digits=None`` keeps every float exact, which the kinematic model uses so that its FK equals
    the DH table to round-off."""
    cfg = cfg or RobotConfig()

    def f(v) -> str:
        return _nums(v, digits)

    def n(x) -> str:
        return _num(x, digits)

    shapes: dict[str, list] = {xarm6.LINK_NAMES[i]: [] for i in range(7)}
    for c in ARM_CAPSULES:
        a, b = np.array(c.a), np.array(c.b)
        mid, rpy, length = _cylinder_origin(a, b)
        link = xarm6.LINK_NAMES[c.link]
        if length > 0:
            shapes[link].append((mid, rpy, f'<cylinder radius="{n(c.radius_m)}" length="{n(length)}"/>'))
        for p in (a, b):
            shapes[link].append((p, (0, 0, 0), f'<sphere radius="{n(c.radius_m)}"/>'))

    out = [f'<?xml version="1.0"?>\n<robot name="{escape(robot_name)}">\n']
    out.append(_link(ROOT_LINK, [
        (cfg.mobile_base_center_m, (0, 0, 0), f'<box size="{f(cfg.mobile_base_size_m)}"/>'),
        (cfg.riser_center_m, (0, 0, 0), f'<box size="{f(cfg.riser_size_m)}"/>'),
    ], digits))
    out.append(_link(ARM_BASE_LINK, shapes[ARM_BASE_LINK], digits))
    out.append(f'  <joint name="arm_base_mount" type="fixed">\n    <parent link="{ROOT_LINK}"/>'
               f'<child link="{ARM_BASE_LINK}"/>\n'
               f'    <origin xyz="{f(cfg.base_mount_xyz_m)}" rpy="{f(cfg.base_mount_rpy_rad)}"/>\n  </joint>\n')
    parent = ARM_BASE_LINK
    for i, name in enumerate(xarm6.JOINT_NAMES):
        child = xarm6.LINK_NAMES[i + 1]
        xyz, rpy = xarm6.JOINT_ORIGINS[i]
        out.append(_link(child, shapes[child], digits))
        out.append(
            f'  <joint name="{name}" type="revolute">\n    <parent link="{parent}"/><child link="{child}"/>\n'
            f'    <origin xyz="{f(xyz)}" rpy="{f(rpy)}"/>\n    <axis xyz="0 0 1"/>\n'
            f'    <limit lower="{n(xarm6.JOINT_LOWER[i])}" upper="{n(xarm6.JOINT_UPPER[i])}" '
            f'effort="{n(xarm6.JOINT_EFFORT_LIMIT[i])}" velocity="{n(xarm6.JOINT_VELOCITY_LIMIT[i])}"/>\n'
            f'  </joint>\n')
        parent = child
    T_left = cfg.T_flange_camera
    right_xyz = T_left[:3, 3] + T_left[:3, 0] * cfg.stereo_baseline_m
    for frame, xyz in ((CAMERA_LEFT_FRAME, cfg.camera_mount_xyz_m), (CAMERA_RIGHT_FRAME, right_xyz)):
        out.append(f'  <link name="{frame}"/>\n')
        out.append(f'  <joint name="{frame}_joint" type="fixed">\n    <parent link="{xarm6.FLANGE_LINK}"/>'
                   f'<child link="{frame}"/>\n'
                   f'    <origin xyz="{f(xyz)}" rpy="{f(cfg.camera_mount_rpy_rad)}"/>\n  </joint>\n')
    out.append("</robot>\n")
    return "".join(out)


def write_urdf(path, cfg: RobotConfig | None = None) -> None:
    """Write build_urdf(cfg) to a file."""
    with open(path, "w", encoding="utf-8") as f:
        f.write(build_urdf(cfg))


#: The URDF of the default (paper's) robot, committed for external viewers; tests keep it current.
DEFAULT_URDF_PATH = Path(__file__).with_name("blightscout_xarm6.urdf")  # package data (*.urdf)


def main(argv: list[str] | None = None) -> int:
    """`python -m robot_model.urdf [OUT]`: write the default robot's URDF (default: the committed copy)."""
    import sys

    args = sys.argv[1:] if argv is None else argv
    out = args[0] if args else DEFAULT_URDF_PATH
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    write_urdf(out)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
