"""ChArUco board / ArUco sheet files and board detection, including the errors for wrong boards."""
from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from calib.board import BoardSpec, parse_squares, write_board_files, write_marker_sheet
from calib.camera_info import RIG_LEFT, load_camera_info
from calib.charuco import CharucoBoardDetector
from calib.errors import CalibrationFailed
from calib.synthetic import charuco_target, project_points, random_board_poses, render_targets, scaled_camera_info


@pytest.fixture(scope="module")
def cam():
    return scaled_camera_info(load_camera_info(RIG_LEFT), 720, 540)


def test_board_files_have_physical_size_and_are_detectable(tmp_path):
    spec = BoardSpec(8, 11, 0.025, 0.018)
    paths = write_board_files(spec, tmp_path, dpi=150, margin_mm=10)
    img = cv2.imread(str(paths["board_png"]), cv2.IMREAD_GRAYSCALE)
    px_per_mm = 150 / 25.4
    assert img.shape[1] == pytest.approx((200 + 20) * px_per_mm, abs=2)
    assert img.shape[0] == pytest.approx((275 + 20) * px_per_mm, abs=2)
    assert paths["board_pdf"].read_bytes()[:4] == b"%PDF"
    params = json.loads(paths["board_json"].read_text())
    assert (params["squares_x"], params["squares_y"], params["square_mm"], params["marker_mm"]) == (8, 11, 25.0, 18.0)
    assert params["dictionary"] == "DICT_4X4_50"
    view = CharucoBoardDetector(spec).detect(img)
    assert len(view) == spec.n_corners


def test_marker_sheet_holds_the_requested_ids(tmp_path):
    paths = write_marker_sheet(tmp_path, ids=range(8), marker_mm=50, dpi=100, pdf=False)
    det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50))
    found = []
    for key in sorted(k for k in paths if k.endswith("_png")):  # 6 plates per A4 page at 50 mm
        corners, ids, _ = det.detectMarkers(cv2.imread(str(paths[key]), cv2.IMREAD_GRAYSCALE))
        found += ids.ravel().tolist()
    assert sorted(found) == list(range(8)) and "sheet_1_png" in paths
    side_px = np.linalg.norm(corners[0][0, 0] - corners[0][0, 1])
    assert side_px == pytest.approx(50 / 25.4 * 100, rel=0.03)
    meta = json.loads(paths["sheet_json"].read_text())
    assert meta["marker_mm"] == 50 and meta["dictionary"] == "DICT_4X4_50"
    with pytest.raises(ValueError, match="ids"):
        write_marker_sheet(tmp_path, ids=[60])


def test_parse_squares_and_spec_validation():
    assert parse_squares("8x11") == (8, 11)
    with pytest.raises(ValueError, match="--squares"):
        parse_squares("8-11")
    with pytest.raises(ValueError, match="marker_m"):
        BoardSpec(8, 11, 0.025, 0.03)
    with pytest.raises(ValueError, match="DICT_4X4_50 has only 50"):
        BoardSpec(11, 11, 0.02, 0.015)


def test_detected_corners_match_the_true_projection(cam):
    spec = BoardSpec()
    T = random_board_poses(spec, [cam], 1, rng=5)[0]
    img = render_targets(cam, [(charuco_target(spec), T)], rng=1)
    view = CharucoBoardDetector(spec).detect(img)
    assert len(view) >= 30
    uv, _ = project_points(cam, T, view.object_points)
    err = np.linalg.norm(uv - view.image_points, axis=1)
    assert np.sqrt(np.mean(err ** 2)) < 0.1 and err.max() < 0.3


def test_no_board_is_one_clear_error(cam):
    blank = np.full((540, 720), 90, np.uint8)
    with pytest.raises(CalibrationFailed, match="no ArUco marker.*no board in view") as e:
        CharucoBoardDetector(BoardSpec()).detect(blank, source="img_007.png")
    assert "img_007.png" in str(e.value)


@pytest.mark.parametrize("other", [BoardSpec(5, 7, 0.03, 0.022), BoardSpec(9, 11, 0.02, 0.015)],
                         ids=["smaller-5x7", "larger-9x11"])
def test_board_of_other_dimensions_is_named(cam, other):
    T = random_board_poses(other, [cam], 1, rng=0)[0]
    img = render_targets(cam, [(charuco_target(other), T)])
    with pytest.raises(CalibrationFailed, match="board of other dimensions"):
        CharucoBoardDetector(BoardSpec(8, 11, 0.025, 0.018)).detect(img)


def test_legacy_pattern_board_is_named_and_detected_with_the_option(cam):
    legacy = BoardSpec(8, 10, 0.025, 0.018, legacy_pattern=True)  # an even row count: the patterns differ
    T = random_board_poses(legacy, [cam], 1, rng=3)[0]
    img = render_targets(cam, [(charuco_target(legacy), T)], rng=1)
    with pytest.raises(CalibrationFailed, match="legacy.*pass --legacy-pattern"):
        CharucoBoardDetector(BoardSpec(8, 10, 0.025, 0.018)).detect(img)
    view = CharucoBoardDetector(legacy).detect(img)
    uv, _ = project_points(cam, T, view.object_points)
    assert len(view) >= 30 and np.sqrt(np.mean(np.sum((uv - view.image_points) ** 2, axis=1))) < 0.1


@pytest.mark.parametrize("dictionary", ["DICT_6X6_250", "DICT_APRILTAG_36h11", "DICT_ARUCO_ORIGINAL"])
def test_markers_of_another_dictionary_are_named(cam, dictionary):
    other = BoardSpec(dictionary=dictionary)
    T = random_board_poses(other, [cam], 1, rng=3)[0]
    img = render_targets(cam, [(charuco_target(other), T)], rng=1)
    family = dictionary.rpartition("_")[0] if dictionary[-1].isdigit() else dictionary
    with pytest.raises(CalibrationFailed, match=f"no ArUco marker of DICT_4X4_50 found, but .* of {family}"):
        CharucoBoardDetector(BoardSpec()).detect(img)
    assert len(CharucoBoardDetector(other).detect(img)) >= 30
