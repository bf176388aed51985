"""Stereo calibration on SIMULATED ChArUco views rendered through known cameras (one set uses the rig's real
calibration files as the truth), view rejection, the report, and the errors for bad input."""
from __future__ import annotations

import json

import numpy as np
import pytest

from calib.board import BoardSpec
from calib.camera_info import CameraInfo, load_camera_info
from calib.errors import CalibrationFailed
from calib.stereo_calibration import (StereoCalibrationOptions, calibrate_stereo, corner_coverage,
                                      format_stereo_report, write_stereo_calibration)
from calib.stereo_model import StereoModel, load_rig_stereo_model
from calib.synthetic import charuco_target, render_targets, scaled_camera_info, synthetic_stereo_views

SPEC = BoardSpec(8, 11, 0.025, 0.018)


@pytest.fixture(scope="module")
def rig_truth():
    """The rig's calibration at 720x540 and 10 SIMULATED stereo views of the board."""
    sm = load_rig_stereo_model()
    left, right = scaled_camera_info(sm.left, 720, 540), scaled_camera_info(sm.right, 720, 540)
    pairs, poses = synthetic_stereo_views(left, right, sm.T_left_right, SPEC, 10, rng=3)
    return left, right, sm, pairs, poses


@pytest.fixture(scope="module")
def rig_result(rig_truth):
    _l, _r, _sm, pairs, _ = rig_truth
    return calibrate_stereo(pairs, SPEC)


def test_recovers_the_rig_calibration(rig_truth, rig_result):
    left, right, sm, _, _ = rig_truth
    res = rig_result
    for est, true in ((res.left, left), (res.right, right)):
        assert est.K[0, 0] == pytest.approx(true.K[0, 0], abs=1.5)  # fx, px (0.17 %)
        assert est.K[1, 1] == pytest.approx(true.K[1, 1], abs=1.5)
        assert est.K[0, 2] == pytest.approx(true.K[0, 2], abs=1.5)  # cx
        assert est.K[1, 2] == pytest.approx(true.K[1, 2], abs=1.5)
        assert est.D[0] == pytest.approx(true.D[0], abs=0.01)
    T_right_left = np.linalg.inv(sm.T_left_right)
    assert res.baseline_m == pytest.approx(sm.baseline_m, abs=5e-4)
    np.testing.assert_allclose(res.T, T_right_left[:3, 3], atol=1e-3)
    ang = np.degrees(np.arccos(np.clip((np.trace(res.R.T @ T_right_left[:3, :3]) - 1) / 2, -1, 1)))
    assert ang < 0.1
    assert res.rms_left_px < 0.2 and res.rms_right_px < 0.2
    assert res.epipolar_rms_px < 0.2
    assert all(v.rejected is None for v in res.views)


def test_written_files_load_as_a_stereo_model(rig_result, tmp_path):
    paths = write_stereo_calibration(rig_result, tmp_path)
    left, right = load_camera_info(paths["left"]), load_camera_info(paths["right"])
    assert left == rig_result.left and right == rig_result.right
    sm = StereoModel(left, right)
    assert sm.baseline_m == pytest.approx(rig_result.baseline_m, rel=1e-6)
    rep = json.loads(paths["report"].read_text())
    assert len(rep["views"]) == 10 and rep["epipolar_check"]["rms_px"] < 0.2
    assert all(v["error_left_px"] is not None for v in rep["views"])
    text = format_stereo_report(rig_result)
    assert "epipolar" in text and "view_009" in text


def test_other_camera_and_a_bad_view_is_rejected():
    """A second SIMULATED pair (640x480, fx 600, 80 mm baseline, mild distortion) plus one view rendered with
    a different lens: that view's error is far above the others and it is rejected."""
    K = np.array([[600.0, 0, 322.0], [0, 601.0, 238.0], [0, 0, 1]])
    P = np.hstack([K, np.zeros((3, 1))])
    left = CameraInfo("cam_a", 640, 480, K, [-0.12, 0.05, 0, 0, 0], np.eye(3), P)
    K2 = np.array([[605.0, 0, 315.0], [0, 604.0, 243.0], [0, 0, 1]])
    right = CameraInfo("cam_b", 640, 480, K2, [-0.10, 0.03, 0, 0, 0], np.eye(3), np.hstack([K2, np.zeros((3, 1))]))
    T_left_right = np.eye(4)
    T_left_right[:3, 3] = (0.08, 0.001, -0.002)
    pairs, poses = synthetic_stereo_views(left, right, T_left_right, SPEC, 9, rng=11, distance_m=(0.4, 0.75))
    wrong_lens = CameraInfo("x", 640, 480, K, [0.15, 0, 0, 0, 0], np.eye(3), P)
    bad_left = render_targets(wrong_lens, [(charuco_target(SPEC), poses[0])])
    pairs.append(("view_bad", bad_left, pairs[0][2]))
    res = calibrate_stereo(pairs, SPEC, camera_names=("cam_a", "cam_b"))
    bad = next(v for v in res.views if v.name == "view_bad")
    assert bad.rejected is not None and "reprojection error" in bad.rejected and "median" in bad.rejected
    assert sum(v.rejected is not None for v in res.views) == 1
    assert res.left.K[0, 0] == pytest.approx(600.0, abs=1.5) and res.left.K[0, 2] == pytest.approx(322.0, abs=1.5)
    assert res.right.K[1, 1] == pytest.approx(604.0, abs=1.5) and res.right.K[1, 2] == pytest.approx(243.0, abs=1.5)
    assert res.baseline_m == pytest.approx(np.linalg.norm(T_left_right[:3, 3]), abs=5e-4)


def test_inconsistent_image_sizes(rig_truth):
    pairs = list(rig_truth[3][:6])
    name, left_img, right_img = pairs[2]
    pairs[2] = (name, left_img[:480, :640], right_img)
    with pytest.raises(CalibrationFailed, match=r"view_002.*640x480.*720x540"):
        calibrate_stereo(pairs, SPEC)


def test_too_few_views(rig_truth):
    with pytest.raises(CalibrationFailed, match="too few views.*3.*need 6"):
        calibrate_stereo(rig_truth[3][:3], SPEC)


def test_no_board_anywhere():
    blank = np.full((540, 720), 80, np.uint8)
    with pytest.raises(CalibrationFailed, match="found in none of 2 pairs"):
        calibrate_stereo([("a", blank, blank), ("b", blank, blank)], SPEC)


def test_swapped_cameras_are_named(rig_truth):
    pairs = [(n, b, a) for n, a, b in rig_truth[3]]
    with pytest.raises(CalibrationFailed, match="swapped"):
        calibrate_stereo(pairs, SPEC)


def test_coverage_and_advice():
    pts = [np.array([[10.0, 10.0], [100.0, 50.0]])]  # only the top-left corner of a 720x540 image
    cov, empty = corner_coverage(pts, (720, 540), (8, 6))
    assert cov == pytest.approx(2 / 48)
    assert "bottom-right" in empty and "top-left" in empty  # top-left has empty cells too
    with pytest.raises(ValueError, match="min_corners"):
        StereoCalibrationOptions(min_corners=2)


def test_view_rejection_is_relative_to_the_sets_spread():
    from calib.stereo_calibration import view_error_limit

    opts = StereoCalibrationOptions()
    gen = np.random.default_rng(0)
    # 20 good views: 13 at 0.02-0.04 px and 7 at 0.10-0.17 px (a fixed 3 x median limit rejected the 7)
    good = np.concatenate([gen.uniform(0.02, 0.04, 13), gen.uniform(0.10, 0.17, 7)])
    limit, why = view_error_limit(good, opts)
    assert good.max() < limit and "min_reject_error_px" in why
    # a set with a wide spread of its own: the limit follows it, below the absolute cap
    wide = np.concatenate([gen.uniform(0.2, 0.5, 19), [0.95]])
    limit, why = view_error_limit(wide, opts)
    assert 0.5 < limit < 0.95 and "robust sigma" in why
    tight = np.concatenate([gen.uniform(0.28, 0.32, 19), [0.6]])
    limit, _ = view_error_limit(tight, opts)
    assert limit < 0.6
    assert view_error_limit(np.array([0.5, 0.6, 3.0, 4.0]), opts)[0] == opts.max_view_error_px
