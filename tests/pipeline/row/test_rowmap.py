"""The row map: merging across stops (the instance layer's association), assignment to the nearest trunk
(the fallback), the per-tree score. Assignment by the wood: tests/pipeline/row/test_wood.py."""
import csv

import numpy as np
import pytest

from pipeline.row.frame import Pose2
from pipeline.row.rowmap import (RowMarker, RowSymptom, assign_to_trees, label_with_gt, merge_across_stops,
                                 nearest_tree, read_tree_instances, read_tree_run, read_tree_symptoms,
                                 row_covariance, score_tree)

TRUNKS = {"T1": (0.0, 0.0), "T2": (0.9, 0.0), "T3": (1.9, 0.0)}


def s(cls, x, y, z, stop, views=3, number=1):
    return RowSymptom(cls, (x, y, z), 0.8, views, stop, number, seen_from=(stop,))


def test_a_symptom_seen_from_two_stops_is_one():
    a = s(1, 0.46, 0.1, 1.2, "T1", views=2)
    b = s(1, 0.48, 0.11, 1.21, "T2", views=4)
    merged = merge_across_stops([a, b])
    assert len(merged) == 1
    m = merged[0]
    assert m.stop == "T2" and m.seen_from == ("T2", "T1")
    # the instance layer's information-weighted mean (equal covariances: the plain mean), its covariance halved
    assert m.position_m[0] == pytest.approx(0.47)
    assert m.sigma_m[0] == pytest.approx(a.sigma_m[0] / np.sqrt(2))


def test_two_symptoms_of_one_stop_stay_two_and_another_class_joins_only_very_close():
    a = s(0, 0.40, 0.1, 1.2, "T1", number=1)
    b = s(0, 0.42, 0.1, 1.2, "T1", number=2)         # that tree's map separated them
    c = s(1, 0.47, 0.1, 1.2, "T2")                    # another class 5 cm away: beyond cross_class_gate_m
    assert len(merge_across_stops([a, b, c])) == 3
    # another class 1 cm away from another stop: one symptom (the detector confused the class in one map)
    d = s(1, 0.41, 0.1, 1.2, "T2", views=1)
    got = merge_across_stops([a, d])
    assert len(got) == 1 and set(got[0].seen_from) == {"T1", "T2"}


def test_far_apart_symptoms_of_two_stops_stay_apart():
    assert len(merge_across_stops([s(0, 0.40, 0.1, 1.2, "T1"), s(0, 0.50, 0.1, 1.2, "T2")])) == 2


def test_a_single_sighting_placed_9_cm_off_from_another_stop_still_merges_but_12_cm_stays_apart():
    # the kept row's double: one canker from two stops 9 cm apart (D2 15 on 1.9 cm per axis: past the layer's
    # 99 % gate, inside the row's 99.9 %); two of one class 12 cm apart are two (beyond the 10 cm gate)
    sig = (0.019, 0.018, 0.015)
    a = RowSymptom(1, (2.918, 0.194, 0.807), 0.9, 1, "T04", 1, seen_from=("T04",), sigma_m=sig)
    b = RowSymptom(1, (2.918, 0.248, 0.735), 0.8, 1, "T05", 2, seen_from=("T05",), sigma_m=sig)
    assert len(merge_across_stops([a, b])) == 1
    c = RowSymptom(1, (2.918, 0.314, 0.807), 0.8, 1, "T05", 2, seen_from=("T05",), sigma_m=(0.05, 0.05, 0.05))
    assert len(merge_across_stops([a, c])) == 2


def test_two_stops_seeing_two_close_symptoms_pair_them_one_to_one():
    # two crooks 5 cm apart, each seen from both stops with a 1 cm offset: two symptoms, not one or three
    got = merge_across_stops([s(0, 0.40, 0.1, 1.2, "T1"), s(0, 0.45, 0.1, 1.2, "T1", number=2),
                              s(0, 0.41, 0.1, 1.2, "T2"), s(0, 0.46, 0.1, 1.2, "T2", number=2)])
    assert len(got) == 2 and all(set(g.seen_from) == {"T1", "T2"} for g in got)
    assert sorted(round(g.position_m[0], 3) for g in got) == [0.405, 0.455]


def test_assignment_to_the_nearest_trunk():
    assert nearest_tree((0.44, 0.3), TRUNKS) == "T1"
    assert nearest_tree((0.46, -0.3), TRUNKS) == "T2"
    got = assign_to_trees([s(0, 1.5, 0.0, 1.0, "T2")], TRUNKS)
    assert got[0].tree_id == "T3"


def test_score_counts_wrong_tree_and_double_counting():
    markers = [RowMarker("T1", 0, 0, (0.2, 0.0, 1.0)), RowMarker("T1", 1, 1, (0.0, 0.02, 0.8)),
               RowMarker("T2", 0, 0, (0.5, 0.0, 1.3))]   # T2's branch reaches over T1's side of the midpoint? no
    found = [s(0, 0.21, 0.0, 1.0, "T1"), s(1, 0.0, 0.02, 0.81, "T1"), s(0, 0.5, 0.0, 1.31, "T1"),
             s(0, 0.22, 0.01, 1.0, "T2")]            # the last: marker T1/0 counted a second time
    rows = label_with_gt(assign_to_trees(found, {"T1": (0.0, 0.0), "T2": (1.0, 0.0)}), markers, 0.1)
    # the T2 marker at x = 0.5 sits nearer T1's trunk: assigned to T1, it is T1's wrong-tree symptom
    t1 = score_tree("T1", rows, markers, 0.1)
    assert t1.wrong_tree == 1 and t1.double_counted == 1
    assert t1.f1_by_class[1] == pytest.approx(1.0)
    assert 0 < t1.f1_by_class[0] < 1
    t2 = score_tree("T2", rows, markers, 0.1)
    assert t2.mean_f1 == 0.0


def test_label_with_gt_is_one_to_one():
    markers = [RowMarker("T1", 3, 0, (0.0, 0.0, 1.0))]
    rows = label_with_gt([s(0, 0.01, 0, 1.0, "T1"), s(0, 0.03, 0, 1.0, "T1", number=2)], markers, 0.1)
    assert sorted(r.gt for r in rows) == ["", "T1/3"]


def test_read_tree_symptoms_moves_the_footprint_frame_into_the_row(tmp_path):
    f = tmp_path / "symptoms.csv"
    with open(f, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["number", "x_m", "y_m", "z_m", "class_id", "mean_confidence", "views"])
        w.writerow([1, "0.1", "-1.0", "1.2", 1, "0.9", 4])
    base = Pose2(2.0, 1.0, 0.0)
    got = read_tree_symptoms(f, "T3", base)
    assert np.allclose(got[0].position_m, (2.1, 0.0, 1.2)) and got[0].stop == "T3" and got[0].views == 4


def test_read_tree_instances_takes_the_reported_instances_with_their_own_covariance(tmp_path):
    f = tmp_path / "instances.csv"
    with open(f, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["instance_id", "class_id", "class_probability", "existence", "reported", "x_m", "y_m", "z_m",
                    "sigma_x_m", "sigma_y_m", "sigma_z_m", "sightings"])
        w.writerow([5, 1, "0.97", "0.88", 1, "0.1", "-1.0", "1.2", "0.03", "0.01", "0.01", 2])
        w.writerow([6, 0, "0.80", "0.40", 0, "0.3", "-1.0", "1.0", "0.01", "0.01", "0.01", 1])   # below reporting
    base = Pose2(2.0, 1.0, np.pi / 2)         # the stop turned a quarter: the map's x is the row's y
    (got,) = read_tree_instances(f, "T3", base)
    assert np.allclose(got.position_m, (3.0, 1.1, 1.2)) and (got.number, got.views, got.class_id) == (5, 2, 1)
    # the instance's 3 cm along its map's x is along the row's y, plus the stop's re-localization
    assert np.allclose(np.square(got.sigma_m), np.diag(row_covariance(got.position_m, base, (0.03, 0.01, 0.01))))
    assert got.sigma_m[1] > got.sigma_m[0]
    assert len(read_tree_instances(f, "T3", base, min_existence=0.3)) == 2
    # a run without instances.csv: its clusters (symptoms.csv)
    (tmp_path / "old").mkdir()
    with open(tmp_path / "old" / "symptoms.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["number", "x_m", "y_m", "z_m", "class_id", "mean_confidence", "views"])
        w.writerow([1, "0.1", "-1.0", "1.2", 1, "0.9", 4])
    assert read_tree_run(tmp_path / "old", "T3", base)[0].number == 1


def test_a_symptom_split_in_one_tree_map_is_not_a_double_count_across_stops():
    markers = [RowMarker("T1", 1, 1, (0.0, 0.02, 0.8))]
    found = [s(1, 0.0, 0.02, 0.81, "T1"), s(1, 0.0, 0.08, 0.8, "T1", number=2)]   # one map, two clusters
    t1 = score_tree("T1", assign_to_trees(found, {"T1": (0.0, 0.0)}), markers, 0.1)
    assert (t1.double_counted, t1.double_in_tree_map) == (0, 1)
    # one of the two also seen from T2's stop (merged there): still T1's map's split, not a double across stops
    found[1] = RowSymptom(1, (0.0, 0.08, 0.8), 0.8, 3, "T2", 1, seen_from=("T2", "T1"))
    t1 = score_tree("T1", assign_to_trees(found, {"T1": (0.0, 0.0)}), markers, 0.1)
    assert (t1.double_counted, t1.double_in_tree_map) == (0, 1)


def test_a_long_row_merges_like_the_stops_one_by_one():
    # 30 stops 1 m apart, each seeing its own 4 symptoms and the next stop's first one again (1 cm off):
    # instances out of every later stop's reach leave the layer, and nothing is lost or merged twice
    found = []
    for k in range(30):
        found += [s(k % 2, k + 0.1 * j, 0.0, 1.0, f"T{k:02d}", number=j) for j in range(4)]
        if k:
            found.append(s((k - 1) % 2, k - 1 + 0.3 + 0.01, 0.0, 1.0, f"T{k:02d}", number=9))
    got = merge_across_stops(found)
    assert len(got) == 30 * 4 and sum(len(g.seen_from) == 2 for g in got) == 29
