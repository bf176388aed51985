"""Shared by the recording verbs: what every recording carries besides the bus (URDF, calibration, config)."""
from __future__ import annotations

from blightscout.config import AppConfig


def recording_attachments(cfg: AppConfig) -> dict[str, tuple[str, bytes]]:
    """The robot's URDF (the viewer draws the arm from it) and the camera calibration files in use."""
    from calib.camera_info import RIG_LEFT, RIG_RIGHT
    from recorder.recorder_node import file_attachments
    from robot_model.urdf import build_urdf

    cams = cfg.cameras
    left = getattr(cams, "left_calibration", "") or RIG_LEFT
    right = getattr(cams, "right_calibration", "") or RIG_RIGHT
    att = {"robot.urdf": ("application/xml", build_urdf(cfg.robot).encode())}
    for name, (media, data) in file_attachments([left, right]).items():
        att[f"calibration/{name}"] = (media, data)
    return att
