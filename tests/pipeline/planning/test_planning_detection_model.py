"""The informative planner's utility math: binary entropy, detect/no-detect information, view quality, and
the set utility in which a cluster counts once at its best quality."""
from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.planning.detection_model import (
    InformativeOptions,
    binary_entropy,
    cluster_information,
    detection_information,
    set_utility,
    view_quality,
)
from pipeline.planning.geometry import look_at_inherit_roll, make_pose

OPT = InformativeOptions()
HALF_FOV = math.radians(17.5)


def _h(x):  # binary entropy by hand, bits
    return 0.0 if x in (0.0, 1.0) else -(x * math.log2(x) + (1 - x) * math.log2(1 - x))


def _look(cam, target):
    R = look_at_inherit_roll(np.array([cam], float), np.array([target], float), np.eye(3))
    return make_pose(R, np.array([cam], float))


def test_binary_entropy():
    np.testing.assert_allclose(binary_entropy(np.array([0.0, 0.5, 1.0, 0.1])), [0.0, 1.0, 0.0, _h(0.1)])


def test_detection_information_is_the_mutual_information_of_the_outcome():
    p, q = 0.3, 0.8
    pd = OPT.false_alarm + (OPT.detect_max - OPT.false_alarm) * q
    pz = p * pd + (1 - p) * OPT.false_alarm
    by_hand = _h(pz) - p * _h(pd) - (1 - p) * _h(OPT.false_alarm)
    assert detection_information(p, q, OPT) == pytest.approx(by_hand, abs=1e-12)
    # nothing to learn about a certain cluster, nor from a look that cannot tell (P_d = false alarm rate)
    np.testing.assert_allclose(detection_information(np.array([0.0, 1.0, 0.5]), np.array([1.0, 1.0, 0.0]), OPT),
                               0.0, atol=1e-12)
    # better looks tell more; an uncertain cluster more than an almost-sure one
    info = detection_information(0.5, np.linspace(0, 1, 11), OPT)
    assert np.all(np.diff(info) > 0)
    assert detection_information(0.5, 1.0, OPT) > detection_information(0.95, 1.0, OPT)


def test_view_quality_distance_axis_incidence_and_occlusion():
    axis_point = np.array([0.0, 0.0, 1.0])          # the tree's centre line: x = y = 0
    c = np.array([[0.0, -0.3, 1.0]])                 # a cluster on the tree's -y face (normal -y)
    ideal = _look([0.0, -0.3 - OPT.ideal_distance_m, 1.0], c[0])
    assert view_quality(ideal, c, axis_point, HALF_FOV, OPT)[0, 0] == pytest.approx(1.0)
    far = _look([0.0, -0.3 - OPT.ideal_distance_m - 2 * OPT.distance_sigma_m, 1.0], c[0])   # 2 sigma beyond
    assert view_quality(far, c, axis_point, HALF_FOV, OPT)[0, 0] == pytest.approx(math.exp(-2.0))
    # seen at 60 deg incidence: cos 60 = 0.5 (distance ideal, on the optical axis)
    s = OPT.ideal_distance_m
    slanted = _look([s * math.sin(math.radians(60)), -0.3 - s * math.cos(math.radians(60)), 1.0], c[0])
    assert view_quality(slanted, c, axis_point, HALF_FOV, OPT)[0, 0] == pytest.approx(0.5)
    # the cluster half-way to the edge of the field of view: 1 - 0.5^2
    off = ideal.copy()
    R = ideal[0, :3, :3]
    tilt = HALF_FOV / 2
    Ry = np.array([[math.cos(tilt), 0, math.sin(tilt)], [0, 1, 0], [-math.sin(tilt), 0, math.cos(tilt)]])
    off[0, :3, :3] = R @ Ry
    assert view_quality(off, c, axis_point, HALF_FOV, OPT)[0, 0] == pytest.approx(0.75)
    # looking away: outside the field of view; from behind the tree: the incidence floor
    away = _look([0.0, -0.3 - s, 1.0], [0.0, -2.0, 1.0])
    assert view_quality(away, c, axis_point, HALF_FOV, OPT)[0, 0] == 0.0
    behind = _look([0.0, -0.3 + s, 1.0], c[0])
    assert view_quality(behind, c, axis_point, HALF_FOV, OPT)[0, 0] == pytest.approx(OPT.incidence_floor)
    blocked = view_quality(ideal, c, axis_point, HALF_FOV, OPT, occluded=np.array([[True]]))
    assert blocked[0, 0] == pytest.approx(OPT.occluded_factor)


def test_set_utility_counts_a_cluster_once_at_its_best_quality():
    p = np.array([0.5, 0.5])
    hist = np.array([0.2, 0.0])
    q1 = np.array([[0.9, 0.0]])
    q2 = np.array([[0.4, 0.6]])
    one = set_utility(np.array([0.0]), q1, p, hist, OPT)
    twice = set_utility(np.array([0.0, 0.0]), np.vstack([q1, q1]), p, hist, OPT)
    assert twice == pytest.approx(one)                  # the same look again adds nothing
    pair = set_utility(np.array([0.0, 0.0]), np.vstack([q1, q2]), p, hist, OPT)
    # only the improvement over the best look taken informs: cluster 0 from 0.2 to 0.9, cluster 1 from 0 to 0.6
    expected = (OPT.w_information * (detection_information(0.5, 0.9, OPT) - detection_information(0.5, 0.2, OPT)
                                     + detection_information(0.5, 0.6, OPT) - detection_information(0.5, 0.0, OPT))
                + OPT.w_quality * ((0.9 - 0.2) + 0.6))
    assert pair == pytest.approx(float(expected))
    # a look no better than one already taken tells nothing
    assert set_utility(np.array([0.0]), np.array([[0.2, 0.0]]), p, hist, OPT) == pytest.approx(0.0)
    # the unknown-space term adds per view; a look no better than the history earns no quality reward
    assert set_utility(np.array([0.5, 0.25]), np.zeros((2, 2)), p, np.ones(2), OPT) == pytest.approx(0.75)


def test_options_are_checked():
    with pytest.raises(ValueError, match="false_alarm"):
        InformativeOptions(false_alarm=0.95)
    with pytest.raises(ValueError, match="view_radius_max_m"):
        InformativeOptions(view_radius_min_m=0.5, view_radius_max_m=0.3)


def test_a_batch_of_sets_scores_as_each_set_alone():
    rng = np.random.default_rng(1)
    vol, q = rng.random((5, 2)), rng.random((5, 2, 3))
    p, hist = rng.random(3), rng.random(3) * 0.5
    batch = set_utility(vol, q, p, hist, OPT)
    np.testing.assert_allclose(batch, [set_utility(vol[k], q[k], p, hist, OPT) for k in range(5)])


def test_cluster_information_better_look_and_relook_rules():
    p = np.array([0.5, 0.9])
    q = np.array([[0.8, 0.8], [0.1, 0.0]])                 # two candidate views, two clusters
    hist = np.array([[0.6, 0.1], [0.4, 0.2]])              # two looks taken
    # better_look: only the improvement over the best look taken (0.6 and 0.2) informs
    better = InformativeOptions(information="better_look")
    got = cluster_information(p, q, hist, better)
    best = hist.max(axis=0)
    np.testing.assert_allclose(got, detection_information(p[None], np.maximum(q, best[None]), better)
                               - detection_information(p[None], best[None], better))
    assert got[1, 0] == pytest.approx(0.0)                  # a worse look than one taken tells nothing
    # relook: the full information of the look, halved per good look taken (cluster 0: two looks >= 0.3)
    relook = InformativeOptions(information="relook", relook_decay=0.5, good_look_quality=0.3)
    got = cluster_information(p, q, hist, relook)
    np.testing.assert_allclose(got, detection_information(p[None], q, relook) * np.array([[0.25, 1.0]]))
    # no looks taken, no clusters: both rules still answer with the right shapes
    np.testing.assert_allclose(cluster_information(p, q, np.zeros((0, 2)), relook),
                               detection_information(p[None], q, relook))
    assert cluster_information(np.zeros(0), np.zeros((3, 0)), np.zeros((0, 0)), relook).shape == (3, 0)
    with pytest.raises(ValueError, match="information"):
        InformativeOptions(information="bayes")
