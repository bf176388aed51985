"""camera_info YAML: the rig's files load as they are, round trip, and one clear error per bad file."""
from __future__ import annotations

import numpy as np
import pytest
import yaml

from calib.camera_info import (RIG_LEFT, RIG_RIGHT, CalibrationError, CameraInfo, camera_info_to_dict,
                               load_camera_info, save_camera_info)



def test_rig_files_load_with_paper_values():
    left, right = load_camera_info(RIG_LEFT), load_camera_info(RIG_RIGHT)
    assert left.camera_name == "firefly_left" and right.camera_name == "firefly_right"
    assert left.size == right.size == (1440, 1080)
    assert left.K[0, 0] == pytest.approx(1749.35962) and left.K[1, 2] == pytest.approx(505.21442)
    assert right.D[1] == pytest.approx(0.170100)
    assert left.P[0, 2] == pytest.approx(788.60532) and right.P[0, 3] == pytest.approx(-104.72209)
    assert left.distortion_model == "plumb_bob" and left.D.shape == (5,)
    assert str(RIG_LEFT) == left.source


@pytest.mark.parametrize("path", [RIG_LEFT, RIG_RIGHT])
def test_round_trip(tmp_path, path):
    info = load_camera_info(path)
    out = tmp_path / "sub" / "cam.yaml"
    save_camera_info(info, out)
    back = load_camera_info(out)
    assert back == info
    for a in "KDRP":
        assert np.array_equal(getattr(back, a), getattr(info, a))
    # The written file is plain camera_info YAML with the same keys as the original.
    assert set(yaml.safe_load(out.read_text())) == set(yaml.safe_load(path.read_text()))


def test_arrays_are_read_only():
    info = load_camera_info(RIG_LEFT)
    with pytest.raises(ValueError):
        info.K[0, 0] = 1.0


def _write(tmp_path, doc, name="bad.yaml"):
    p = tmp_path / name
    p.write_text(doc if isinstance(doc, str) else yaml.safe_dump(doc))
    return p


def _rig_doc():
    return yaml.safe_load(RIG_LEFT.read_text())


def _mutations():
    def drop(key):
        def f(d):
            del d[key]
        return f

    def setv(path, value):
        def f(d):
            node = d
            for k in path[:-1]:
                node = node[k]
            node[path[-1]] = value
        return f

    return [
        ("missing K", drop("camera_matrix"), "camera_matrix", "missing"),
        ("missing width", drop("image_width"), "image_width", "missing"),
        ("missing P", drop("projection_matrix"), "projection_matrix", "missing"),
        ("K too few values", setv(["camera_matrix", "data"], [1.0] * 8), "camera_matrix.data", "needs 9"),
        ("P declared 3x3", setv(["projection_matrix", "cols"], 3), "projection_matrix", "3x4"),
        ("D non-numeric", setv(["distortion_coefficients", "data"], ["a", 0, 0, 0, 0]),
         "distortion_coefficients.data", "numbers"),
        ("D wrong count", setv(["distortion_coefficients"], {"rows": 1, "cols": 3, "data": [0, 0, 0]}),
         "distortion_coefficients", "coefficients"),
        ("unknown model", setv(["distortion_model"], "fancy"), "distortion_model", "expected one of"),
        ("R not a rotation", setv(["rectification_matrix", "data"], [2, 0, 0, 0, 1, 0, 0, 0, 1]),
         "rectification_matrix", "rotation"),
        ("negative width", setv(["image_width"], -5), "image_width", "positive"),
        ("size inconsistent with K", setv(["image_width"], 640), "camera_matrix", "outside"),
        ("K last row", setv(["camera_matrix", "data"], [1, 0, 1, 0, 1, 1, 0, 0, 2]), "camera_matrix", "fx"),
        ("matrix not a mapping", setv(["camera_matrix"], [1, 2, 3]), "camera_matrix", "mapping"),
    ]


@pytest.mark.parametrize("label,mutate,key,words", _mutations(), ids=[m[0] for m in _mutations()])
def test_bad_files_name_file_and_key(tmp_path, label, mutate, key, words):
    doc = _rig_doc()
    mutate(doc)
    p = _write(tmp_path, doc)
    with pytest.raises(CalibrationError) as ei:
        load_camera_info(p)
    msg = str(ei.value)
    assert str(p) in msg, msg
    assert ei.value.key == key, msg
    assert words in msg, msg
    assert isinstance(ei.value, ValueError)


def test_not_yaml_and_not_mapping(tmp_path):
    p = _write(tmp_path, "image_width: [1, 2\n", "broken.yaml")
    with pytest.raises(CalibrationError, match="broken.yaml: <yaml>"):
        load_camera_info(p)
    p = _write(tmp_path, "- 1\n- 2\n", "list.yaml")
    with pytest.raises(CalibrationError, match="list.yaml: <document>: expected a YAML mapping"):
        load_camera_info(p)


def test_missing_file():
    with pytest.raises(FileNotFoundError):
        load_camera_info("/nonexistent/cam.yaml")


def test_direct_construction_validates_shapes():
    info = load_camera_info(RIG_LEFT)
    with pytest.raises(CalibrationError, match="projection_matrix: expected shape"):
        CameraInfo("x", 1440, 1080, info.K, info.D, info.R, info.K, "plumb_bob")
    d = camera_info_to_dict(info)
    assert d["projection_matrix"]["cols"] == 4 and len(d["distortion_coefficients"]["data"]) == 5
