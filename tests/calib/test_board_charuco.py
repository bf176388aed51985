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
    from PIL import Image

    spec = BoardSpec(8, 11, 0.025, 0.018)
    paths = write_board_files(spec, tmp_path, dpi=150, margin_mm=10, page="fit")
    img = cv2.imread(str(paths["board_png"]), cv2.IMREAD_GRAYSCALE)
    px_per_mm = 150 / 25.4
    params = json.loads(paths["board_json"].read_text())
    assert params["page_mm"] == pytest.approx([200 + 20, 275 + 20 + 12])  # + the scale bar strip
    assert img.shape[1] == pytest.approx(220 * px_per_mm, abs=1)
    assert img.shape[0] == pytest.approx(307 * px_per_mm, abs=1)
    # the PNG says its DPI (pHYs stores whole pixels per metre: 5906 for 150 dpi)
    assert Image.open(paths["board_png"]).info["dpi"] == pytest.approx((150, 150), abs=0.05)
    assert paths["board_pdf"].read_bytes()[:5] == b"%PDF-"
    assert (params["squares_x"], params["squares_y"], params["square_mm"], params["marker_mm"]) == (8, 11, 25.0, 18.0)
    assert params["dictionary"] == "DICT_4X4_50" and params["board_origin_mm"] == [10, 10]
    view = CharucoBoardDetector(spec).detect(img)
    assert len(view) == spec.n_corners


@pytest.mark.parametrize("spec", [BoardSpec(), BoardSpec(8, 10, 0.025, 0.018, legacy_pattern=True),
                                  BoardSpec(5, 7, 0.03, 0.024, dictionary="DICT_APRILTAG_36h11")],
                         ids=["4x4", "legacy", "apriltag"])
def test_drawn_board_is_opencvs_own_layout(spec):
    """The vector geometry rasterised at 100 px per square equals OpenCV's CharucoBoard.generateImage."""
    from calib.board import board_page_geometry, make_charuco_board
    from calib.printable import Page, rasterize

    page = Page(spec.size_m[0] * 1e3, spec.size_m[1] * 1e3)
    board_page_geometry(spec, page, 0.0, 0.0)
    mine = rasterize(page, dpi=100 / (spec.square_m * 1e3) * 25.4)
    ref = make_charuco_board(spec).generateImage((mine.shape[1], mine.shape[0]), marginSize=0, borderBits=1)
    assert mine.shape == ref.shape and np.array_equal(mine, ref)


def test_pdf_is_vector_and_its_corners_are_within_0p05_mm_at_600_dpi(tmp_path):
    """Rasterised by PDFium (an independent renderer) at 600 dpi, every detected corner lies within 0.05 mm of
    where the board geometry puts it on the page; the scale bar is 100 mm long; the PNG agrees too."""
    import pypdfium2 as pdfium
    from PIL import Image

    spec = BoardSpec()
    paths = write_board_files(spec, tmp_path, dpi=600, page="A4")
    meta = json.loads(paths["board_json"].read_text())
    assert meta["page_mm"] == [210, 297]
    pdf_bytes = paths["board_pdf"].read_bytes()
    assert b"/Image" not in pdf_bytes  # no embedded raster: vector paths only
    doc = pdfium.PdfDocument(str(paths["board_pdf"]))
    try:
        assert len(doc) == 1
        w_pt, h_pt = doc[0].get_size()
        assert (w_pt, h_pt) == pytest.approx((210 / 25.4 * 72, 297 / 25.4 * 72), abs=0.01)
        pdf_img = doc[0].render(scale=600 / 72, grayscale=True).to_numpy()
    finally:
        doc.close()
    pdf_img = pdf_img[..., 0] if pdf_img.ndim == 3 else pdf_img
    png_img = np.asarray(Image.open(paths["board_png"]))
    px_per_mm = 600 / 25.4
    for img in (pdf_img, png_img):
        view = CharucoBoardDetector(spec).detect(img)
        assert len(view) == spec.n_corners
        # pixel centres at integer coordinates (OpenCV): device coordinate X is pixel X - 0.5
        expected = (np.array(meta["board_origin_mm"]) + view.object_points[:, :2] * 1e3) * px_per_mm - 0.5
        err_mm = np.linalg.norm(view.image_points - expected, axis=1) / px_per_mm
        assert err_mm.max() < 0.05, err_mm.max()
        # the scale bar: the row 1 mm below its top edge, black from end to end
        y_bar = (meta["board_origin_mm"][1] + 275 + 4 + 1) * px_per_mm
        row = img[int(round(y_bar))] < 128
        cols = np.nonzero(row)[0]
        assert (cols[-1] + 1 - cols[0]) / px_per_mm == pytest.approx(100.0, abs=0.1)


def test_board_must_fit_the_page(tmp_path):
    with pytest.raises(ValueError, match=r"does not fit Letter.*--page A4"):
        write_board_files(BoardSpec(), tmp_path, page="Letter")
    with pytest.raises(ValueError, match=r"does not fit A4.*--page A3"):
        write_board_files(BoardSpec(8, 11, 0.03, 0.022), tmp_path, page="A4")
    with pytest.raises(ValueError, match="page: must be one of A4, Letter, A3"):
        write_board_files(BoardSpec(), tmp_path, page="B5")
    paths = write_board_files(BoardSpec(8, 11, 0.03, 0.022), tmp_path, dpi=72, page="a3", pdf=False)
    assert json.loads(paths["board_json"].read_text())["page_mm"] == [297, 420]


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


def test_dictionary_names_in_any_spelling():
    from calib.board import dictionary_name

    assert dictionary_name("5x5_100") == "DICT_5X5_100"
    assert dictionary_name("dict_apriltag_36h11") == dictionary_name("DICT_APRILTAG_36H11") == "DICT_APRILTAG_36h11"
    assert BoardSpec(dictionary="aruco_original").dictionary == "DICT_ARUCO_ORIGINAL"
    with pytest.raises(ValueError, match="DICT_7X7_1000.*got 'DICT_9X9_1'"):
        BoardSpec(dictionary="DICT_9X9_1")


def test_marker_sheet_pdf_is_vector_with_true_size_codes(tmp_path):
    import pypdfium2 as pdfium

    paths = write_marker_sheet(tmp_path, ids=range(3), marker_mm=50, dpi=72, dictionary="DICT_5X5_50")
    assert b"/Image" not in paths["sheet_0_pdf"].read_bytes()
    doc = pdfium.PdfDocument(str(paths["sheet_0_pdf"]))
    try:
        img = doc[0].render(scale=300 / 72, grayscale=True).to_numpy()
    finally:
        doc.close()
    img = img[..., 0] if img.ndim == 3 else img
    det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_5X5_50))
    corners, ids, _ = det.detectMarkers(img)
    assert sorted(ids.ravel().tolist()) == [0, 1, 2]
    sides_mm = [np.linalg.norm(c[0, 0] - c[0, 1]) / (300 / 25.4) for c in corners]
    assert sides_mm == pytest.approx([50.0] * 3, abs=0.15)
