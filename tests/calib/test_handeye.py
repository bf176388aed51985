"""Hand-eye calibration (camera on the flange) from arm poses and board views: exact poses, SIMULATED
board images rendered from forward kinematics, the TOML the robot config reads, and degenerate input."""
from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest

from calib.board import BoardSpec
from calib.camera_info import RIG_LEFT, load_camera_info
from calib.charuco import CharucoBoardDetector
from calib.errors import CalibrationFailed
from calib.handeye import (HandEyeOptions, calibrate_hand_eye_from_views, camera_mount_toml, format_hand_eye_report,
                           matrix_to_xyz_rpy, rotation_angle_deg, solve_hand_eye, write_camera_mount)
from calib.synthetic import (board_facing_camera, charuco_target, random_arm_views, render_targets,
                             scaled_camera_info)
from robot_model.config import RobotConfig, pose_matrix
from robot_model.kinematics import RobotModel

SPEC = BoardSpec()
TRUE_XYZ = (-0.032, -0.052, 0.118)  # a mount a few mm / ~1 deg off the paper's design values
TRUE_RPY = (0.01, -0.02, 0.015)
HOME = np.radians([0, -45, -45, 0, 0, 90])


@pytest.fixture(scope="module")
def scene():
    cfg = RobotConfig(camera_mount_xyz_m=TRUE_XYZ, camera_mount_rpy_rad=TRUE_RPY)
    rm = RobotModel(cfg)
    cam = scaled_camera_info(load_camera_info(RIG_LEFT), 720, 540)
    T_map_board = board_facing_camera(rm.fk_camera(HOME), SPEC, 0.5)
    qs = random_arm_views(rm, HOME, T_map_board, SPEC, cam, 9, rng=1, spread_rad=0.4, min_visible=0.5)
    A = [rm.fk_flange(q) for q in qs]
    B = [np.linalg.inv(rm.fk_camera(q)) @ T_map_board for q in qs]
    return cfg, rm, cam, T_map_board, qs, A, B


def _err(T_est, T_true):
    d = np.linalg.inv(T_true) @ T_est
    return np.linalg.norm(d[:3, 3]) * 1e3, rotation_angle_deg(d[:3, :3])


def test_exact_poses_all_methods(scene):
    cfg, _rm, _cam, _Tb, _qs, A, B = scene
    res = solve_hand_eye(A, B)
    assert {s.method for s in res.solutions} == {"TSAI", "PARK", "HORAUD", "ANDREFF", "DANIILIDIS"}
    for s in res.solutions:
        mm, deg = _err(s.T_flange_camera, cfg.T_flange_camera)
        assert mm < 2.0 and deg < 0.2, s.method
        assert s.spread_translation_mm < 0.1
    mm, deg = _err(res.best.T_flange_camera, cfg.T_flange_camera)
    assert mm < 0.01 and deg < 0.001
    xyz, rpy = res.xyz_rpy
    np.testing.assert_allclose(xyz, TRUE_XYZ, atol=1e-5)
    np.testing.assert_allclose(rpy, TRUE_RPY, atol=1e-5)


def test_from_rendered_board_images(scene):
    cfg, _rm, cam, _Tb, qs, A, B = scene
    det = CharucoBoardDetector(SPEC)
    target = charuco_target(SPEC)
    views = [det.detect(render_targets(cam, [(target, b)], rng=i)) for i, b in enumerate(B)]
    res = calibrate_hand_eye_from_views(A, views, cam.K, cam.D)
    mm, deg = _err(res.best.T_flange_camera, cfg.T_flange_camera)
    assert res.best.method == "REFINED"
    assert mm < 2.0 and deg < 0.2
    assert res.best.reprojection_rms_px < 0.2
    closed = [s for s in res.solutions if s.method != "REFINED"]
    assert len(closed) == 5 and all(s.reprojection_rms_px >= res.best.reprojection_rms_px for s in closed)
    text = format_hand_eye_report(res, RobotConfig().T_flange_camera)
    assert "DANIILIDIS" in text and "<- best" in text


def test_toml_round_trips_into_the_robot_config(scene, tmp_path):
    cfg, _rm, _cam, _Tb, _qs, A, B = scene
    res = solve_hand_eye(A, B)
    robot = tomllib.loads(camera_mount_toml(res))["robot"]
    T = pose_matrix(robot["camera_mount_xyz_m"], robot["camera_mount_rpy_rad"])
    mm, deg = _err(T, cfg.T_flange_camera)
    assert mm < 0.01 and deg < 0.001
    # an existing setup file: only the two keys of [robot] change
    setup = tmp_path / "field.toml"
    setup.write_text('[run]\nname = "x"\n\n[robot]\nstereo_baseline_m = 0.0604\ncamera_mount_xyz_m = [0, 0, 0]\n'
                     '\n[mapping]\nresolution_m = 0.04\n')
    write_camera_mount(res, setup)
    write_camera_mount(res, setup)  # twice: no duplicated keys or comments
    doc = tomllib.loads(setup.read_text())
    assert doc["run"]["name"] == "x" and doc["mapping"]["resolution_m"] == 0.04
    assert doc["robot"]["stereo_baseline_m"] == 0.0604
    np.testing.assert_allclose(doc["robot"]["camera_mount_xyz_m"], TRUE_XYZ, atol=1e-5)
    assert setup.read_text().count("# blightscout calib handeye") == 1
    RobotConfig(**doc["robot"])  # the keys are RobotConfig's
    new = tmp_path / "new" / "mount.toml"
    write_camera_mount(res, new)
    assert "[robot]" in new.read_text()


def test_matrix_to_xyz_rpy_inverts_pose_matrix():
    rpy = (0.3, -1.1, 2.5)
    xyz, back = matrix_to_xyz_rpy(pose_matrix((1, 2, 3), rpy))
    np.testing.assert_allclose(back, rpy, atol=1e-12)
    np.testing.assert_allclose(xyz, (1, 2, 3))


def test_degenerate_and_too_few_poses(scene):
    _cfg, _rm, _cam, T_map_board, _qs, A, B = scene
    with pytest.raises(CalibrationFailed, match="too few poses.*3.*need 5"):
        solve_hand_eye(A[:3], B[:3])
    # pure translations of the flange: X's translation is unobservable
    shifted = []
    for k in range(6):
        T = A[0].copy()
        T[:3, 3] += 0.02 * np.array([k % 2, k % 3, 1.0])
        shifted.append(T)
    X = pose_matrix(TRUE_XYZ, TRUE_RPY)
    Bs = [np.linalg.inv(T @ X) @ T_map_board for T in shifted]
    with pytest.raises(CalibrationFailed, match="rotate the flange by at most 0.0 deg"):
        solve_hand_eye(shifted, Bs)
    # rotations about one axis only
    one_axis = []
    for k in range(6):
        R = pose_matrix((0, 0, 0), (0, 0, math.radians(8 * k)))
        one_axis.append(A[0] @ R)
    Bs = [np.linalg.inv(T @ X) @ T_map_board for T in one_axis]
    with pytest.raises(CalibrationFailed, match="one axis"):
        solve_hand_eye(one_axis, Bs)
    with pytest.raises(CalibrationFailed, match="usable board view: 0.*pose_005: no board detected"):
        calibrate_hand_eye_from_views(A[:2] + A[:4], [None] * 6, np.eye(3), np.zeros(5))
    with pytest.raises(ValueError, match="methods"):
        HandEyeOptions(methods=("NOPE",))
