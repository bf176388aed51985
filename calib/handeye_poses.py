"""A safe, varied set of arm poses around a calibration board, for a live hand-eye calibration.

Given an estimate of the board pose in the map frame (e.g. from one view at the current pose with the
configured camera mount), camera viewpoints are laid on a spherical cap above the board: the camera at
distance d from the board centre, its optical axis through the centre (plus a small aim offset so the board
also lands off-centre in the image), view directions tilted ``tilt`` from the board normal at evenly spread
azimuths. Each viewpoint is solved with ``RobotModel.ik_camera_solutions`` (seeded from the previous pose,
the nearest of up to four solutions kept, so the arm moves little between poses) and kept only if the
configuration is collision-free (``CollisionModel``, when given: robot, base, ground, workspace box), and
the board projects into the image with at least
``min_visible`` of its corners. Hand-eye needs rotations about different axes: the spread azimuths give them.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from calib.board import BoardSpec, board_corners_m
from calib.camera_info import CameraInfo
from calib.errors import CalibrationFailed
from calib.synthetic import project_points


@dataclass
class HandEyePoseOptions:
    """Options of the live hand-eye pose set (TOML section ``[calib.handeye_poses]``)."""

    #: Number of poses to return.
    n_poses: int = 12
    #: Camera distance from the board centre (m): near and far ends, alternating.
    distance_m: tuple[float, float] = (0.40, 0.55)
    #: Tilts of the view direction from the board normal (deg), cycled; 0 = straight on.
    tilts_deg: tuple[float, ...] = (0.0, 20.0, 30.0)
    #: Aim offset in the board plane (m): the optical axis passes this far from the centre.
    aim_offset_m: float = 0.03
    #: A pose must see at least this fraction of the board's corners.
    min_visible: float = 0.6
    #: Candidate viewpoints tried before giving up (several per returned pose).
    max_candidates: int = 60

    def __post_init__(self) -> None:
        if self.n_poses < 3:
            raise ValueError(f"n_poses: must be >= 3, got {self.n_poses}")
        self.distance_m = tuple(float(v) for v in self.distance_m)  # type: ignore[assignment]
        if len(self.distance_m) != 2 or not 0.1 <= self.distance_m[0] <= self.distance_m[1] <= 3.0:
            raise ValueError(f"distance_m: must be [near, far] with 0.1 <= near <= far <= 3, got {self.distance_m}")
        self.tilts_deg = tuple(float(v) for v in self.tilts_deg)  # type: ignore[assignment]
        if not self.tilts_deg or not all(0 <= t <= 60 for t in self.tilts_deg):
            raise ValueError(f"tilts_deg: must be angles in [0, 60], got {self.tilts_deg}")
        if self.aim_offset_m < 0:
            raise ValueError(f"aim_offset_m: must be >= 0, got {self.aim_offset_m}")
        if not 0 < self.min_visible <= 1:
            raise ValueError(f"min_visible: must be in (0, 1], got {self.min_visible}")
        if self.max_candidates < self.n_poses:
            raise ValueError(f"max_candidates: must be >= n_poses ({self.n_poses}), got {self.max_candidates}")


def board_visible_fraction(cam: CameraInfo, T_map_cam: np.ndarray, T_map_board: np.ndarray, spec: BoardSpec,
                           margin_px: float = 8.0) -> float:
    """Fraction of the board's corners that project into ``cam``'s image (with a margin), camera at T_map_cam."""
    uv, z = project_points(cam, np.linalg.inv(T_map_cam) @ T_map_board, board_corners_m(spec))
    inside = ((z > 0.05) & (uv[:, 0] > margin_px) & (uv[:, 0] < cam.width - 1 - margin_px)
              & (uv[:, 1] > margin_px) & (uv[:, 1] < cam.height - 1 - margin_px))
    return float(inside.mean())


def handeye_pose_set(robot_model, T_map_board: np.ndarray, spec: BoardSpec, cam: CameraInfo,
                     q_start: np.ndarray, opts: HandEyePoseOptions | None = None, collision=None) -> list[np.ndarray]:
    """Joint configurations (rad) viewing the board at ``T_map_board`` (module docstring); raises
    CalibrationFailed when fewer than ``n_poses`` safe viewpoints exist (board out of reach or too close to
    an obstacle)."""
    opts = opts or HandEyePoseOptions()
    T_map_board = np.asarray(T_map_board, float)
    R_b = T_map_board[:3, :3]
    w, h = spec.size_m
    centre = T_map_board[:3, :3] @ np.array([w / 2, h / 2, 0.0]) + T_map_board[:3, 3]
    normal_towards_camera = -R_b[:, 2]  # board z points into the board
    ex, ey = R_b[:, 0], R_b[:, 1]
    golden = math.pi * (3 - math.sqrt(5))  # azimuth step: spreads views evenly for any count
    poses: list[np.ndarray] = []
    seed = np.asarray(q_start, float)
    tried = 0
    reasons = {"ik": 0, "collision": 0, "visibility": 0}
    for k in range(opts.max_candidates):
        if len(poses) == opts.n_poses:
            break
        tried += 1
        tilt = math.radians(opts.tilts_deg[k % len(opts.tilts_deg)])
        az = k * golden
        d = opts.distance_m[k % 2]
        direction = (math.cos(tilt) * normal_towards_camera
                     + math.sin(tilt) * (math.cos(az) * ex + math.sin(az) * ey))
        eye = centre + d * direction
        aim = centre + opts.aim_offset_m * (math.cos(az + 1.0) * ex + math.sin(az + 1.0) * ey)
        axis = (aim - eye) / np.linalg.norm(aim - eye)
        accept = (lambda q: not collision.in_collision(q)) if collision is not None else None
        sols = robot_model.ik_camera_solutions(eye, axis, seeds=[seed], accept=accept, max_solutions=4)
        if not sols:
            reasons["ik" if accept is None else "collision"] += 1
            continue
        # the solution nearest the previous pose: short, predictable moves between viewpoints
        q = min(sols, key=lambda s: float(np.max(np.abs(s - seed))))
        if board_visible_fraction(cam, robot_model.fk_camera(q), T_map_board, spec) < opts.min_visible:
            reasons["visibility"] += 1
            continue
        poses.append(q)
        seed = q
    if len(poses) < opts.n_poses:
        raise CalibrationFailed("<board pose>", "handeye poses",
                                f"only {len(poses)} of {opts.n_poses} safe viewpoints around the board at "
                                f"{np.round(centre, 3).tolist()} m ({tried} tried; no IK or in collision: "
                                f"{reasons['ik'] + reasons['collision']}, board not in view: {reasons['visibility']}); "
                                f"move the board closer to the arm's front workspace")
    return poses
