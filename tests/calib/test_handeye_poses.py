"""The live hand-eye pose set: reachable, collision-free viewpoints around the board that see it and make
the hand-eye problem well-posed."""
from __future__ import annotations

import numpy as np
import pytest

from calib.board import BoardSpec
from calib.camera_info import RIG_LEFT, load_camera_info
from calib.errors import CalibrationFailed
from calib.handeye import solve_hand_eye
from calib.handeye_poses import HandEyePoseOptions, board_visible_fraction, handeye_pose_set
from calib.synthetic import board_facing_camera, scaled_camera_info
from robot_model.collision import CollisionModel
from robot_model.kinematics import RobotModel

SPEC = BoardSpec()
HOME = np.radians([0, -45, -45, 0, 0, 90])


@pytest.fixture(scope="module")
def setup():
    rm = RobotModel()
    return rm, CollisionModel(rm.cfg), scaled_camera_info(load_camera_info(RIG_LEFT), 720, 540)


def test_pose_set_is_safe_visible_and_well_posed(setup):
    rm, col, cam = setup
    T_map_board = board_facing_camera(rm.fk_camera(HOME), SPEC, 0.5)
    opts = HandEyePoseOptions(n_poses=10)
    qs = handeye_pose_set(rm, T_map_board, SPEC, cam, HOME, opts, collision=col)
    assert len(qs) == 10
    for q in qs:
        assert not col.in_collision(q)
        assert rm.limits.within(q)
        assert board_visible_fraction(cam, rm.fk_camera(q), T_map_board, SPEC) >= opts.min_visible
        d = np.linalg.norm(rm.fk_camera(q)[:3, 3] - (T_map_board[:3, :3] @ [0.1, 0.1375, 0] + T_map_board[:3, 3]))
        assert 0.35 < d < 0.6
    A = [rm.fk_flange(q) for q in qs]
    B = [np.linalg.inv(rm.fk_camera(q)) @ T_map_board for q in qs]
    res = solve_hand_eye(A, B)  # raises if the poses lacked rotation about two axes
    assert np.linalg.norm((np.linalg.inv(rm.T_flange_camera) @ res.best.T_flange_camera)[:3, 3]) < 1e-4


def test_unreachable_board_is_one_clear_error(setup):
    rm, col, cam = setup
    T_far = board_facing_camera(rm.fk_camera(HOME), SPEC, 3.0)
    with pytest.raises(CalibrationFailed, match="safe viewpoints around the board"):
        handeye_pose_set(rm, T_far, SPEC, cam, HOME, HandEyePoseOptions(n_poses=5, max_candidates=10), collision=col)
    with pytest.raises(ValueError, match="tilts_deg"):
        HandEyePoseOptions(tilts_deg=(80.0,))
