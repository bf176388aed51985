"""ArUco ground-truth survey: SIMULATED stereo captures of 5 cm DICT_4X4_50 plates from several arm poses
(rig calibration as the camera truth, poses by forward kinematics), triangulation, fusion, GT YAML."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from calib.errors import CalibrationFailed
from calib.ground_truth import load_ground_truth, save_ground_truth
from calib.markers import (MarkerSighting, MarkerSurveyOptions, format_marker_report, fuse_sightings,
                           survey_markers)
from calib.stereo_model import StereoModel, load_rig_stereo_model
from calib.synthetic import marker_scene_targets, project_points, render_stereo_scene, scaled_camera_info
from robot_model.kinematics import RobotModel

HOME = np.radians([0, -45, -45, 0, 0, 90])
IDS = [0, 2, 5, 6, 9, 13]


@pytest.fixture(scope="module")
def survey():
    rm = RobotModel()
    rig = load_rig_stereo_model()
    left, right = scaled_camera_info(rig.left, 720, 540), scaled_camera_info(rig.right, 720, 540)
    stereo = StereoModel(left, right)
    Tc = rm.fk_camera(HOME)
    gen = np.random.default_rng(4)
    markers = {}
    for k, mid in enumerate(IDS):  # a 3 x 2 grid 12 cm apart, 0.40-0.65 m ahead, plates tilted up to ~20 deg
        offset = np.array([(k % 3 - 1) * 0.12, (k // 3 - 0.5) * 0.12, gen.uniform(0.40, 0.65)])
        T = np.eye(4)
        T[:3, :3] = Tc[:3, :3] @ cv2.Rodrigues(gen.uniform(-0.35, 0.35, 3))[0]
        T[:3, 3] = Tc[:3, 3] + Tc[:3, :3] @ offset
        markers[mid] = T
    scene = marker_scene_targets(markers, 0.05)
    centres = np.array([T[:3, 3] for T in markers.values()])
    captures = []
    while len(captures) < 4:  # arm poses around home from which both cameras see every marker
        q = HOME + gen.uniform(-0.15, 0.15, 6)
        T_map_cam = rm.fk_camera(q)
        ok = True
        for info, T_lx in ((left, np.eye(4)), (right, stereo.T_left_right)):
            uv, z = project_points(info, np.linalg.inv(T_map_cam @ T_lx), centres)
            ok &= bool(np.all((uv[:, 0] > 50) & (uv[:, 0] < 670) & (uv[:, 1] > 50) & (uv[:, 1] < 490) & (z > 0)))
        if ok:
            l_img, r_img = render_stereo_scene(left, right, stereo.T_left_right, T_map_cam, scene, rng=len(captures))
            captures.append((f"capture_{len(captures)}", l_img, r_img, T_map_cam))
    return stereo, markers, captures


def test_marker_positions_within_5mm(survey, tmp_path):
    stereo, markers, captures = survey
    res = survey_markers(captures, stereo)
    assert [m.marker_id for m in res.markers] == IDS
    for m in res.markers:
        err_mm = np.linalg.norm(m.position - markers[m.marker_id][:3, 3]) * 1e3
        assert err_mm < 5.0, (m.marker_id, err_mm)
        assert m.n_sightings == 4 and m.spread_mm < 5.0
        assert m.class_id == (0 if m.marker_id < 6 else 1)
    for s in res.sightings:
        assert s.edge_m == pytest.approx(0.05, rel=0.03)
    path = save_ground_truth(res.ground_truth, tmp_path / "gt.yaml")
    gt = load_ground_truth(path)
    assert gt.frame_id == "husky/a200_base_footprint" and len(gt) == 6
    np.testing.assert_allclose(gt.positions, res.ground_truth.positions)
    assert gt.count(0) == 3 and gt.count(1) == 3
    text = format_marker_report(res)
    assert "spread" in text and "canker" in text


def test_class_overrides_and_rule():
    opts = MarkerSurveyOptions(crook_ids_below=7, class_overrides={"3": 1, 12: 0})
    assert [opts.class_of(i) for i in (0, 3, 6, 7, 12)] == [0, 1, 0, 1, 0]
    with pytest.raises(ValueError, match="class_overrides.4"):
        MarkerSurveyOptions(class_overrides={"4": 2})


def test_fusion_drops_an_outlier_sighting():
    base = np.array([0.1, -0.9, 1.2])
    s = [MarkerSighting(3, f"c{i}", base + d, 0.05, 0.5) for i, d in
         enumerate([np.zeros(3), np.array([1e-3, 0, 0]), np.array([0, -1e-3, 0]), np.array([0.06, 0, 0])])]
    (f,) = fuse_sightings(s, MarkerSurveyOptions())
    assert f.n_sightings == 3 and f.n_outliers == 1
    np.testing.assert_allclose(f.position, base + [1e-3 / 3, -1e-3 / 3, 0], atol=1e-9)


def test_wrong_marker_size_is_named(survey):
    stereo, _markers, captures = survey
    with pytest.raises(CalibrationFailed, match="wrong --marker-mm"):
        survey_markers(captures[:1], stereo, MarkerSurveyOptions(marker_m=0.10))


def test_no_markers_and_wrong_image_size(survey):
    stereo, _markers, captures = survey
    blank = np.full((540, 720), 70, np.uint8)
    with pytest.raises(CalibrationFailed, match="no DICT_4X4_50 marker triangulated in 1 captures"):
        survey_markers([("empty", blank, blank, np.eye(4))], stereo)
    name, l_img, r_img, T = captures[0]
    with pytest.raises(CalibrationFailed, match=r"capture_0.*360x270.*720x540"):
        survey_markers([(name, l_img[::2, ::2], r_img, T)], stereo)
    with pytest.raises(CalibrationFailed, match="no stereo captures"):
        survey_markers([], stereo)


def test_markers_of_another_dictionary_are_named(survey):
    from calib.synthetic import marker_scene_targets, render_stereo_scene

    stereo, markers, captures = survey
    name, _l, _r, T = captures[0]
    scene = marker_scene_targets(markers, 0.05, dictionary="DICT_5X5_50")
    l_img, r_img = render_stereo_scene(stereo.left, stereo.right, stereo.T_left_right, T, scene)
    with pytest.raises(CalibrationFailed, match="no DICT_4X4_50 marker.*markers of DICT_5X5_50 are in view"):
        survey_markers([(name, l_img, r_img, T)], stereo)
    res = survey_markers([(name, l_img, r_img, T)] * 2, stereo, MarkerSurveyOptions(dictionary="DICT_5X5_50"))
    assert sorted(m.marker_id for m in res.markers) == IDS
