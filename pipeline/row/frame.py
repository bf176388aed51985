"""Planar poses and the row frame.

Frames (z up everywhere, metres, radians):

- ``row``: the orchard row's own frame, fixed to the ground: x along the row (the direction the robot drives
  first), y to the left of it, origin on the line of trunks at the first tree's stop unless the stops file
  says otherwise. Trunks of a straight row lie on y = 0.
- ``odom``: the mobile base's odometry frame (drifts with distance driven).
- ``base footprint`` (the map frame of each tree's inspection): the robot's footprint at its stop.

A `Pose2` (x, y, yaw) of frame B in frame A maps B's points into A: p_A = R(yaw) p_B + (x, y). Composition
``a @ b`` chains them (A<-B @ B<-C = A<-C); ``inverse()`` turns A<-B into B<-A.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# the base driver's angle wrap, (-pi, pi]: odometry yaws and row headings must wrap the same way
from drivers.base import wrap_angle as wrap


@dataclass(frozen=True)
class Pose2:
    """Frame B in frame A: position (x, y) in metres, heading yaw in radians (CCW from A's x axis)."""

    x: float
    y: float
    yaw: float

    def __matmul__(self, other: "Pose2") -> "Pose2":
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return Pose2(self.x + c * other.x - s * other.y, self.y + s * other.x + c * other.y,
                     wrap(self.yaw + other.yaw))

    def inverse(self) -> "Pose2":
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return Pose2(-(c * self.x + s * self.y), -(-s * self.x + c * self.y), wrap(-self.yaw))

    def apply(self, points) -> np.ndarray:
        """Points (..., 2) or (..., 3) of frame B in frame A (z unchanged)."""
        p = np.asarray(points, dtype=np.float64)
        out = p.copy()
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        out[..., 0] = c * p[..., 0] - s * p[..., 1] + self.x
        out[..., 1] = s * p[..., 0] + c * p[..., 1] + self.y
        return out

    def matrix(self) -> np.ndarray:
        """The 4x4 homogeneous transform A<-B (a rotation about z and a translation in the plane)."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        T = np.eye(4)
        T[:2, :2] = [[c, -s], [s, c]]
        T[0, 3], T[1, 3] = self.x, self.y
        return T

    def distance_to(self, other: "Pose2") -> float:
        return math.hypot(other.x - self.x, other.y - self.y)

    def as_list(self) -> list[float]:
        return [round(self.x, 6), round(self.y, 6), round(self.yaw, 8)]

    @staticmethod
    def from_list(v) -> "Pose2":
        return Pose2(float(v[0]), float(v[1]), float(v[2]))


def stop_pose(trunk_row_xy, trunk_footprint_xy, side: str) -> Pose2:
    """The base footprint's pose in the row frame at which the tree whose trunk is at `trunk_row_xy` (row
    frame) is seen at `trunk_footprint_xy` (the inspection's own frame, e.g. (0, -1): 1.0 m to the robot's
    right, the paper's set-up). side "right": the robot drives along +x with the row on its right;
    "left": it drives along -x (the row is on its left going +x, so it comes back the other way)."""
    if side not in ("right", "left"):
        raise ValueError(f"side: must be 'right' or 'left', got {side!r}")
    yaw = 0.0 if side == "right" else math.pi
    c, s = math.cos(yaw), math.sin(yaw)
    fx, fy = float(trunk_footprint_xy[0]), float(trunk_footprint_xy[1])
    return Pose2(float(trunk_row_xy[0]) - (c * fx - s * fy), float(trunk_row_xy[1]) - (s * fx + c * fy), yaw)


def localize_from_landmark(landmark_row: Pose2, landmark_in_base: Pose2) -> Pose2:
    """The base footprint's pose in the row frame from one landmark (an ArUco marker on a trunk) whose pose in
    the row frame is known (`landmark_row`, row<-marker) and was measured in the base footprint frame
    (`landmark_in_base`, base<-marker): row<-base = row<-marker @ (base<-marker)^-1."""
    return landmark_row @ landmark_in_base.inverse()


def odom_correction(base_row: Pose2, base_odom: Pose2) -> Pose2:
    """row<-odom such that the odometry pose `base_odom` (odom<-base) lands on `base_row` (row<-base)."""
    return base_row @ base_odom.inverse()


def map_odom(stop_row: Pose2, row_odom: Pose2) -> Pose2:
    """map<-odom for the tf tree, where map is a tree's inspection frame, the footprint of its stop as
    re-localized (`stop_row` = row<-footprint), and `row_odom` = row<-odom the current odometry correction:
    map<-odom = (row<-map)^-1 @ row<-odom. At the stop, map<-odom @ odom<-base = identity: the base is at the
    origin of the inspection's map, as the inspection assumed."""
    return stop_row.inverse() @ row_odom


__all__ = ["Pose2", "localize_from_landmark", "map_odom", "odom_correction", "stop_pose", "wrap"]
