"""calib.ground_truth: the paper's GT YAML, bundled files, round trip, clear errors."""
from __future__ import annotations

import numpy as np
import pytest

from calib.ground_truth import (
    BUNDLED_GT_NAMES,
    GroundTruth,
    GroundTruthFormatError,
    GTMarker,
    bundled_ground_truth_path,
    load_bundled_ground_truth,
    load_ground_truth,
    save_ground_truth,
)

# Per-file counts of UPSTREAM.md §4.7 (points, crooks, cankers).
PAPER_COUNTS = {
    "sim_tree_1_gt": (11, 4, 7),
    "sim_tree_2_gt": (11, 6, 5),
    "sim_tree_3_gt": (12, 6, 6),
    "sim_tree_4_gt": (15, 8, 7),
    "sim_tree_5_gt": (12, 6, 6),
    "aruco_gt_points_lab": (7, 7, 0),
}


@pytest.mark.parametrize("name", BUNDLED_GT_NAMES)
def test_bundled_files_have_the_papers_counts(name):
    gt = load_bundled_ground_truth(name)
    n, crooks, cankers = PAPER_COUNTS[name]
    assert len(gt) == n
    assert gt.count(0) == crooks and gt.count(1) == cankers
    assert gt.frame_id == "husky/a200_base_footprint"
    assert gt.positions.shape == (n, 3)


def test_tree_1_first_marker_values():
    gt = load_bundled_ground_truth(1)
    m = gt.markers[0]
    assert (m.id, m.class_id) == (0, 0)
    np.testing.assert_allclose(m.position, [0.343228, -0.643121, 1.03402])
    assert m.last_seen == 0.0
    assert bundled_ground_truth_path(1).name == "sim_tree_1_gt.yaml"


def test_lab_file_keeps_last_seen_with_trailing_comments():
    gt = load_bundled_ground_truth("aruco_gt_points_lab")
    assert gt.markers[0].last_seen == pytest.approx(106.512)


@pytest.mark.parametrize("name", BUNDLED_GT_NAMES)
def test_round_trip_is_exact(tmp_path, name):
    gt = load_bundled_ground_truth(name)
    out = save_ground_truth(gt, tmp_path / "sub" / "gt.yaml")
    back = load_ground_truth(out)
    assert back.frame_id == gt.frame_id
    np.testing.assert_array_equal(back.positions, gt.positions)
    np.testing.assert_array_equal(back.class_ids, gt.class_ids)
    np.testing.assert_array_equal(back.ids, gt.ids)
    assert [m.last_seen for m in back.markers] == [m.last_seen for m in gt.markers]


def test_save_without_last_seen_and_empty(tmp_path):
    gt = GroundTruth("map", (GTMarker(3, 1, np.array([0.1, -1.0, 0.5])),))
    text = save_ground_truth(gt, tmp_path / "a.yaml").read_text()
    assert "last_seen" not in text and "frame_id: map" in text
    assert load_ground_truth(tmp_path / "a.yaml").markers[0].last_seen is None
    empty = load_ground_truth(save_ground_truth(GroundTruth("map", ()), tmp_path / "e.yaml"))
    assert len(empty) == 0 and empty.positions.shape == (0, 3)


BAD = {
    "missing_frame": ("markers: []\n", "missing key 'frame_id'"),
    "missing_markers": ("frame_id: map\n", "missing key 'markers'"),
    "markers_not_list": ("frame_id: map\nmarkers: 3\n", "'markers' must be a list"),
    "missing_class": ("frame_id: map\nmarkers:\n  - id: 0\n    position: {x: 0, y: 0, z: 0}\n",
                      "markers[0]: missing key 'class_id'"),
    "bad_class": ("frame_id: map\nmarkers:\n  - id: 0\n    class_id: 2\n    position: {x: 0, y: 0, z: 0}\n",
                  "markers[0].class_id"),
    "missing_z": ("frame_id: map\nmarkers:\n  - id: 0\n    class_id: 0\n    position: {x: 0, y: 0}\n",
                  "markers[0].position: missing key 'z'"),
    "text_x": ("frame_id: map\nmarkers:\n  - id: 0\n    class_id: 0\n    position: {x: abc, y: 0, z: 0}\n",
               "markers[0].position.x: expected a number"),
    "dup_id": ("frame_id: map\nmarkers:\n  - {id: 1, class_id: 0, position: {x: 0, y: 0, z: 0}}\n"
               "  - {id: 1, class_id: 1, position: {x: 1, y: 0, z: 0}}\n", "duplicate marker ids [1]"),
    "not_yaml": ("frame_id: [unclosed\n", "not valid YAML"),
    "top_list": ("- 1\n- 2\n", "expected a mapping"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_malformed_files_raise_one_clear_error(tmp_path, case):
    text, expected = BAD[case]
    p = tmp_path / f"{case}.yaml"
    p.write_text(text)
    with pytest.raises(GroundTruthFormatError) as e:
        load_ground_truth(p)
    assert expected in str(e.value)
    assert str(p) in str(e.value)


def test_missing_file_and_unknown_bundled_name(tmp_path):
    with pytest.raises(GroundTruthFormatError, match="cannot read"):
        load_ground_truth(tmp_path / "nope.yaml")
    with pytest.raises(ValueError, match="unknown name"):
        bundled_ground_truth_path(9)
