"""`blightscout calib markers` on a SIMULATED survey folder: a marker seen in one capture only is listed as
unconfirmed and not written, the uncalibrated default camera mount is warned about, and the id -> class
map is stated in --help, printed, and written in the GT header exactly as applied."""
from __future__ import annotations

import json

import numpy as np
import pytest

from blightscout.cli import main
from calib.camera_info import save_camera_info
from calib.captures import StereoCaptureData, save_capture_folder
from calib.ground_truth import load_ground_truth
from calib.stereo_model import StereoModel, load_rig_stereo_model
from calib.synthetic import marker_scene_targets, render_stereo_scene, scaled_camera_info
from robot_model.kinematics import RobotModel

HOME = np.radians([0, -45, -45, 0, 0, 90])


@pytest.fixture(scope="module")
def survey(tmp_path_factory, markers_ahead):
    """Markers 1 and 7 in three captures, marker 8 in the first only (hidden in the others)."""
    tmp = tmp_path_factory.mktemp("markers")
    rig = load_rig_stereo_model()
    left, right = scaled_camera_info(rig.left, 720, 540), scaled_camera_info(rig.right, 720, 540)
    save_camera_info(left, tmp / "left.yaml")
    save_camera_info(right, tmp / "right.yaml")
    stereo = StereoModel(left, right)
    rm = RobotModel()
    markers = markers_ahead(rm.fk_camera(HOME), [1, 7, 8])
    caps = []
    for i, dq in enumerate([np.zeros(6), np.radians([2, 1, -1, 2, 2, 0]), np.radians([-2, -1, 1, 0, -2, 3])]):
        q = HOME + dq
        seen = markers if i == 0 else {k: v for k, v in markers.items() if k != 8}
        l_img, r_img = render_stereo_scene(left, right, stereo.T_left_right, rm.fk_camera(q),
                                           marker_scene_targets(seen), rng=i)
        caps.append(StereoCaptureData(f"{i:03d}", l_img, r_img, q))
    folder = save_capture_folder(caps, tmp / "survey")
    sets = ["--set", f'cameras.left_calibration="{tmp / "left.yaml"}"',
            "--set", f'cameras.right_calibration="{tmp / "right.yaml"}"']
    return folder, sets, markers


def test_single_sighting_is_unconfirmed_and_the_default_mount_is_warned(survey, tmp_path, capsys):
    folder, sets, markers = survey
    out = tmp_path / "gt.yaml"
    assert main(["calib", "markers", str(folder), "--out", str(out)] + sets) == 0
    cap = capsys.readouterr()
    gt = load_ground_truth(out)
    assert sorted(gt.ids.tolist()) == [1, 7]  # 8 was seen once: not fused
    for mk in gt.markers:
        assert np.linalg.norm(mk.position - markers[mk.id][:3, 3]) < 5e-3
    assert "marker 8: UNCONFIRMED: seen in 1 capture(s)" in cap.out
    assert "WARNING: the camera mount is the uncalibrated default" in cap.err
    header = out.read_text()
    assert "unconfirmed (seen in fewer than 2 captures, not written): 8 (1x)" in header
    assert "WARNING: the camera mount is the uncalibrated default" in header
    expected = "class map: ids < 6 -> shepherds_crook (0), other ids -> canker (1); applied: " \
               "shepherds_crook: 1; canker: 7"
    assert expected in cap.out and expected in header
    report = json.loads((tmp_path / "gt_report.json").read_text())
    assert report["unconfirmed"] == {"8": 1} and [m["id"] for m in report["markers"]] == [1, 7]
    assert report["markers"][0]["sightings"] >= 2 and report["warnings"][0].startswith("the camera mount")
    assert {s["capture"] for s in report["sightings"] if s["id"] == 8} == {"000"}
    # --min-sightings 1 keeps it
    assert main(["calib", "markers", str(folder), "--out", str(out), "--min-sightings", "1"] + sets) == 0
    assert sorted(load_ground_truth(out).ids.tolist()) == [1, 7, 8]


def test_class_map_as_applied_and_a_calibrated_mount(survey, tmp_path, capsys):
    folder, sets, _markers = survey
    out = tmp_path / "gt.yaml"
    mount = ["--set", "robot.camera_mount_xyz_m=[0.001, -0.0565, 0.1188]"]  # a (pretend) handeye result
    assert main(["calib", "markers", str(folder), "--out", str(out), "--crook-ids-below", "8",
                 "--class", "1=canker"] + sets + mount) == 0
    cap = capsys.readouterr()
    assert "WARNING" not in cap.err
    assert {mk.id: mk.class_id for mk in load_ground_truth(out).markers} == {1: 1, 7: 0}
    expected = ("class map: ids < 8 -> shepherds_crook (0), other ids -> canker (1); overrides: 1 -> canker (1); "
                "applied: shepherds_crook: 7; canker: 1")
    assert expected in cap.out and expected in out.read_text()
    # classes of a bundled tree's GT (tree 4: ids 0-7 crooks, 8-14 cankers)
    assert main(["calib", "markers", str(folder), "--out", str(out), "--classes-from", "sim_tree_4_gt"] + sets) == 0
    assert {mk.id: mk.class_id for mk in load_ground_truth(out).markers} == {1: 0, 7: 0}
    assert "7 -> shepherds_crook (0)" in capsys.readouterr().out
    assert main(["calib", "markers", str(folder), "--out", str(out), "--classes-from", "nope.yaml"] + sets) == 2
    assert "nope.yaml" in capsys.readouterr().err
    assert main(["calib", "markers", str(folder), "--out", str(out), "--class", "1=tree"] + sets) == 2
    assert "--class: expected ID=CLASS" in capsys.readouterr().err


def test_help_states_the_class_map(capsys):
    with pytest.raises(SystemExit):
        main(["calib", "markers", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "id below --crook-ids-below (default 6" in text and "shepherd's crook (class 0)" in text
    assert "canker (class 1)" in text
