"""A URDF's kinematic tree and primitive visuals, for the viewer (no robot_model import: recorder sees only bus).

Forward kinematics of a joint: T_parent_child(q) = T_origin(xyz, rpy) @ R(axis, q) for revolute/continuous,
T_origin @ Trans(axis * q) for prismatic, T_origin for fixed. URDF rpy is fixed-axis roll-pitch-yaw:
R = Rz(yaw) Ry(pitch) Rx(roll). `link_poses(q)` returns T_root_link (4x4, metres) for every link; the root is
the link that is no joint's child (for our robot: base_footprint = the map frame).
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np


class UrdfError(ValueError):
    """The URDF text cannot be used (names the element)."""


def rpy_matrix(r: float, p: float, y: float) -> np.ndarray:
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def axis_angle_matrix(axis: np.ndarray, angle: float) -> np.ndarray:
    a = axis / np.linalg.norm(axis)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)


def _origin(el) -> np.ndarray:
    T = np.eye(4)
    o = el.find("origin") if el is not None else None
    if o is not None:
        T[:3, 3] = [float(v) for v in o.get("xyz", "0 0 0").split()]
        T[:3, :3] = rpy_matrix(*[float(v) for v in o.get("rpy", "0 0 0").split()])
    return T


@dataclass
class Visual:
    kind: str                 # "box" | "cylinder" | "sphere" | "mesh"
    T_link_visual: np.ndarray
    size: tuple[float, ...]   # box (x, y, z); cylinder (radius, length); sphere (radius,); mesh: scale
    mesh_filename: str = ""


@dataclass
class Joint:
    name: str
    kind: str
    parent: str
    child: str
    T_origin: np.ndarray
    axis: np.ndarray


@dataclass
class UrdfChain:
    name: str
    root: str
    joints: list[Joint]                               # parents before children
    visuals: dict[str, list[Visual]] = field(default_factory=dict)

    @property
    def links(self) -> list[str]:
        return [self.root] + [j.child for j in self.joints]

    @property
    def movable_joints(self) -> list[str]:
        return [j.name for j in self.joints if j.kind != "fixed"]

    def link_poses(self, q: Mapping[str, float]) -> dict[str, np.ndarray]:
        """T_root_link for every link; joints missing from `q` are at 0."""
        out = {self.root: np.eye(4)}
        for j in self.joints:
            T = j.T_origin
            v = float(q.get(j.name, 0.0))
            if j.kind in ("revolute", "continuous"):
                M = np.eye(4)
                M[:3, :3] = axis_angle_matrix(j.axis, v)
                T = T @ M
            elif j.kind == "prismatic":
                M = np.eye(4)
                M[:3, 3] = j.axis * v
                T = T @ M
            out[j.child] = out[j.parent] @ T
        return out


def parse_urdf(text: str) -> UrdfChain:
    """Kinematic tree and primitive visuals of a URDF document."""
    try:
        root = ET.fromstring(text)
    except ET.ParseError as e:
        raise UrdfError(f"URDF is not valid XML: {e}") from e
    if root.tag != "robot":
        raise UrdfError(f"URDF root element must be <robot>, got <{root.tag}>")
    visuals: dict[str, list[Visual]] = {}
    link_names = []
    for link in root.findall("link"):
        name = link.get("name")
        link_names.append(name)
        vs = []
        for v in link.findall("visual"):
            g = v.find("geometry")
            if g is None or not len(g):
                continue
            shape = g[0]
            T = _origin(v)
            if shape.tag == "box":
                vs.append(Visual("box", T, tuple(float(x) for x in shape.get("size").split())))
            elif shape.tag == "cylinder":
                vs.append(Visual("cylinder", T, (float(shape.get("radius")), float(shape.get("length")))))
            elif shape.tag == "sphere":
                vs.append(Visual("sphere", T, (float(shape.get("radius")),)))
            elif shape.tag == "mesh":
                scale = tuple(float(x) for x in shape.get("scale", "1 1 1").split())
                vs.append(Visual("mesh", T, scale, shape.get("filename", "")))
        visuals[name] = vs
    joints: dict[str, Joint] = {}
    for j in root.findall("joint"):
        p, c = j.find("parent"), j.find("child")
        if p is None or c is None:
            raise UrdfError(f"joint {j.get('name')!r}: needs <parent> and <child>")
        ax = j.find("axis")
        axis = np.array([float(v) for v in (ax.get("xyz") if ax is not None else "1 0 0").split()])
        joints[c.get("link")] = Joint(j.get("name"), j.get("type", "fixed"), p.get("link"), c.get("link"),
                                      _origin(j), axis)
    roots = [n for n in link_names if n not in joints]
    if len(roots) != 1:
        raise UrdfError(f"URDF must have exactly one root link, found {roots}")
    ordered: list[Joint] = []
    frontier = [roots[0]]
    children: dict[str, list[Joint]] = {}
    for jt in joints.values():
        children.setdefault(jt.parent, []).append(jt)
    while frontier:
        link = frontier.pop(0)
        for jt in children.get(link, []):
            ordered.append(jt)
            frontier.append(jt.child)
    return UrdfChain(root.get("name", "robot"), roots[0], ordered, visuals)
