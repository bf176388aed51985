"""Evaluation against hand-computed cases, for the paper's counting and the strict one-to-one variant."""
from __future__ import annotations

import numpy as np
import pytest

from calib.ground_truth import GroundTruth, GTMarker, bundled_ground_truth_path, load_ground_truth
from pipeline.evaluation import (
    EvaluationOptions,
    GroundTruthOutsideRoiError,
    PredictedSymptom,
    evaluate_grid,
    match_clusters,
)


def gt_of(*items):
    return GroundTruth("husky/a200_base_footprint",
                       tuple(GTMarker(i, c, np.array(p, dtype=float)) for i, (c, p) in enumerate(items)))


def cl(c, x, y=0.0, z=0.0):
    return PredictedSymptom(c, np.array([x, y, z]))


# GT: two crooks 0.15 m apart, two cankers. Clusters (index: class, x):
#   0: crook 0.075  -> within t of both crooks (counted twice by the paper)
#   1: canker -0.05 -> near crook g0 only (class mismatch)
#   2: canker 1.02, 3: canker 0.98 -> both near canker g2 (duplicates)
#   4: crook 5.0, 5: canker 6.0 -> near nothing
#   6: crook 2.05   -> near canker g3 (class mismatch)
CASE_GT = gt_of((0, (0.0, 0, 0)), (0, (0.15, 0, 0)), (1, (1.0, 0, 0)), (1, (2.0, 0, 0)))
CASE_CLUSTERS = [cl(0, 0.075), cl(1, -0.05), cl(1, 1.02), cl(1, 0.98), cl(0, 5.0), cl(1, 6.0), cl(0, 2.05)]


def test_paper_counting_hand_computed():
    r = match_clusters(CASE_CLUSTERS, CASE_GT, radius_m=0.10)
    assert r.classes == (0, 1)
    m0, m1 = r.paper[0], r.paper[1]
    # crook: TP_c = 1 + 1 (cluster 0 twice); FP = 1 unmatched (4) + 1 mismatched (6)
    #        TP_p = 2 (g0, g1); FN = 0 unseen + 1 with a mismatch (g0 is both TP and FN)
    assert (m0.tp_clusters, m0.fp_clusters, m0.tp_points, m0.fn_points) == (2, 2, 2, 1)
    assert m0.precision == pytest.approx(0.5) and m0.recall == pytest.approx(2 / 3)
    assert m0.f1 == pytest.approx(2 * 0.5 * (2 / 3) / (0.5 + 2 / 3))
    # canker: TP_c = 2 (clusters 2, 3 at g2); FP = 1 unmatched (5) + 1 mismatched (1)
    #         TP_p = 1 (g2); FN = 1 (g3 has only a mismatched cluster)
    assert (m1.tp_clusters, m1.fp_clusters, m1.tp_points, m1.fn_points) == (2, 2, 1, 1)
    assert (m1.precision, m1.recall, m1.f1) == pytest.approx((0.5, 0.5, 0.5))
    assert r.mean_f1("paper") == pytest.approx((m0.f1 + 0.5) / 2)
    # the match lists behind it
    assert r.gt_matches[0].correct == (0,) and r.gt_matches[0].mismatched == (1,)
    assert r.gt_matches[1].correct == (0,) and r.gt_matches[1].mismatched == ()
    assert r.gt_matches[2].correct == (2, 3)
    assert r.gt_matches[3].correct == () and r.gt_matches[3].mismatched == (6,)
    assert r.unmatched_clusters == (4, 5)


def test_strict_counting_hand_computed():
    r = match_clusters(CASE_CLUSTERS, CASE_GT, radius_m=0.10)
    s0, s1 = r.strict[0], r.strict[1]
    # crook: cluster 0 can serve one GT only: TP 1; clusters 4, 6 are FP; one crook GT is missed
    assert (s0.tp_clusters, s0.fp_clusters, s0.tp_points, s0.fn_points) == (1, 2, 1, 1)
    assert (s0.precision, s0.recall) == pytest.approx((1 / 3, 1 / 2))
    assert s0.f1 == pytest.approx(0.4)
    # canker: one of clusters 2/3 matches g2; 1, 5 and the duplicate are FP; g3 missed
    assert (s1.tp_clusters, s1.fp_clusters, s1.tp_points, s1.fn_points) == (1, 3, 1, 1)
    assert s1.f1 == pytest.approx(2 * 0.25 * 0.5 / 0.75)
    assert r.mean_f1("strict") == pytest.approx((0.4 + 1 / 3) / 2)
    assert len(r.strict_pairs) == 2
    assert r.mean_f1_strict < r.mean_f1_paper


def test_a_cluster_near_two_other_class_gt_points_is_two_false_positives():
    gt = gt_of((1, (0.0, 0, 0)), (1, (0.15, 0, 0)))
    r = match_clusters([cl(0, 0.075)], gt, radius_m=0.10, classes=[0, 1])
    assert (r.paper[0].fp_clusters, r.paper[0].tp_clusters) == (2, 0)
    assert (r.paper[0].precision, r.paper[0].recall, r.paper[0].f1) == (0.0, 0.0, 0.0)   # 0/0 -> 0
    assert (r.paper[1].tp_points, r.paper[1].fn_points) == (0, 2)
    assert r.strict[0].fp_clusters == 1 and r.strict[1].fn_points == 2
    assert match_clusters([cl(0, 0.075)], gt, 0.10).classes == (1,)        # default: the GT's classes


def test_radius_is_inclusive_and_configurable():
    gt = gt_of((0, (0.0, 0, 0)))
    assert match_clusters([cl(0, 0.08)], gt, radius_m=0.08).paper[0].tp_clusters == 1
    assert match_clusters([cl(0, 0.09)], gt, radius_m=0.08).paper[0].tp_clusters == 0
    assert match_clusters([cl(0, 0.09)], gt, radius_m=0.10).paper[0].tp_clusters == 1


@pytest.mark.parametrize("radius", [0.05, 0.08, 0.10])
@pytest.mark.parametrize("direction", [(1.0, 0.0, 0.0), (0.0, -0.6, 0.8)])
def test_radius_is_probed_on_both_sides_of_its_boundary(radius, direction):
    """A cluster 1 % inside the radius matches, 1 % outside does not, for both countings and through the
    grid evaluation's options: a radius a few per cent too large or too small fails here."""
    u = np.asarray(direction)
    gt = gt_of((0, (0.1, -1.0, 0.8)))
    for factor, inside in ((0.99, True), (1.01, False)):
        c = PredictedSymptom(0, gt.markers[0].position + factor * radius * u)
        r = match_clusters([c], gt, radius_m=radius)
        assert (r.paper[0].tp_points, r.paper[0].fn_points) == ((1, 0) if inside else (0, 1)), (factor, radius)
        assert (r.paper[0].tp_clusters, r.paper[0].fp_clusters) == ((1, 0) if inside else (0, 1))
        assert r.strict_pairs == (((0, 0),) if inside else ())
        assert r.unmatched_clusters == (() if inside else (0,))


@pytest.mark.parametrize("factor, inside", [(0.97, True), (1.03, False)])
def test_evaluate_grid_uses_the_configured_radius(factor, inside):
    """evaluate_grid passes EvaluationOptions.radius_m on unchanged: one voxel cluster, the marker placed 3 %
    inside or outside the configured radius from the cluster's centroid."""
    grid_mod = pytest.importorskip("pipeline.mapping.grid")
    grid = grid_mod.SemanticOccupancyGrid(np.array([-0.5, -1.5, 0.1]), np.array([0.5, -0.5, 1.7]))
    p = np.array([[0.1, -1.0, 1.1]])
    for _ in range(2):
        grid.integrate(p, np.array([0]), np.array([0.8], np.float32), np.zeros(1, bool), np.array([0.0, -0.5, 1.0]))
    centroid = grid.clusters()[0].centroid
    radius = 0.08
    gt = gt_of((0, tuple(np.asarray(centroid) + np.array([0.0, 0.0, factor * radius]))))
    r = evaluate_grid(grid, gt, EvaluationOptions(radius_m=radius))
    assert r.paper[0].tp_points == (1 if inside else 0)


def test_predicted_symptom_from_any_cluster_like_object():
    """from_cluster takes class_id and centroid from any object; support defaults to one voxel and unknown
    (NaN) confidences; the result is immutable."""
    class Bare:
        class_id, centroid = 1, (0.1, 0.2, 0.3)

    p = PredictedSymptom.from_cluster(Bare())
    assert p.class_id == 1 and p.centroid.tolist() == [0.1, 0.2, 0.3] and p.voxel_count == 1
    assert np.isnan(p.mean_confidence) and np.isnan(p.max_confidence)
    with pytest.raises(AttributeError):
        p.class_id = 0  # frozen


def test_greedy_would_fail_where_the_assignment_succeeds():
    # cluster A is near both GT points, B only near the first: one-to-one must pair A-g1, B-g0
    gt = gt_of((0, (0.0, 0, 0)), (0, (0.12, 0, 0)))
    r = match_clusters([cl(0, 0.05), cl(0, -0.06)], gt, radius_m=0.10)
    assert r.strict[0].tp_points == 2 and r.strict[0].f1 == pytest.approx(1.0)


def test_no_predictions_and_perfect_predictions_on_the_bundled_tree1_gt():
    gt = load_ground_truth(bundled_ground_truth_path("sim_tree_1_gt"))
    roi = ((-0.55, -1.55, 0.1), (0.55, -0.45, 2.0))
    empty = match_clusters([], gt, radius_m=0.08, roi=roi)
    assert empty.classes == (0, 1)
    assert empty.paper[0].fn_points == 4 and empty.paper[1].fn_points == 7
    assert empty.mean_f1_paper == 0.0 and empty.mean_f1_strict == 0.0
    perfect = match_clusters([PredictedSymptom(m.class_id, m.position + 0.01) for m in gt.markers], gt, 0.08, roi=roi)
    for rule in ("paper", "strict"):
        for m in perfect.metrics(rule).values():
            assert (m.precision, m.recall, m.f1) == (1.0, 1.0, 1.0)


def test_gt_outside_the_roi_is_an_error():
    gt = gt_of((0, (0.0, 0, 0)), (1, (0.0, 0, 3.0)))
    with pytest.raises(GroundTruthOutsideRoiError, match="marker 1"):
        match_clusters([], gt, 0.1, roi=((-1, -1, -1), (1, 1, 1)))
    with pytest.raises(ValueError, match="radius_m"):
        match_clusters([], gt, 0.0)


def test_evaluate_grid_on_the_real_map():
    grid_mod = pytest.importorskip("pipeline.mapping.grid")
    roi = (np.array([-0.5, -1.5, 0.1]), np.array([0.5, -0.5, 1.7]))
    grid = grid_mod.SemanticOccupancyGrid(*roi)
    origin = np.array([0.0, -0.5, 1.0])
    crook = np.array([0.1, -1.0, 1.1])
    pts = crook + np.array([[dx, 0.0, dz] for dx in (-0.02, 0.02) for dz in (-0.02, 0.02)])
    bg = np.array([[-0.3, -1.1, 0.8]])
    for _ in range(2):
        grid.integrate(np.vstack([pts, bg]), np.array([0, 0, 0, 0, -1]), np.array([0.8] * 4 + [0.5], np.float32),
                       np.zeros(5, bool), origin)
    gt = gt_of((0, tuple(crook)), (1, (0.3, -1.0, 0.5)))
    r = evaluate_grid(grid, gt, EvaluationOptions(radius_m=0.08))
    assert [p.class_id for p in r.predictions] == [0]           # background never forms a cluster
    assert r.paper[0].tp_points == 1 and r.paper[0].f1 == pytest.approx(1.0)
    assert r.paper[1].fn_points == 1 and r.paper[1].f1 == 0.0
    assert r.mean_f1_paper == pytest.approx(0.5)
    far = gt_of((0, (0.0, 0.0, 3.0)))
    with pytest.raises(GroundTruthOutsideRoiError):
        evaluate_grid(grid, far)


def test_evaluation_options_validation():
    with pytest.raises(ValueError, match="radius_m"):
        EvaluationOptions(radius_m=-1.0)
    with pytest.raises(ValueError, match="min_cluster_voxels"):
        EvaluationOptions(min_cluster_voxels=0)


@pytest.mark.parametrize("tree,roi", [
    (1, ((-0.55, -1.55, 0.1), (0.55, -0.45, 2.0))), (2, ((-0.5, -1.5, 0.1), (0.5, -0.5, 1.9))),
    (3, ((-0.4, -1.4, 0.1), (0.4, -0.6, 2.0))), (4, ((-0.5, -1.5, 0.1), (0.5, -0.5, 1.7))),
    (5, ((-0.8, -1.6, 0.1), (0.8, -0.4, 1.2)))])
def test_bundled_sim_gt_lies_inside_the_papers_roi(tree, roi):
    gt = load_ground_truth(bundled_ground_truth_path(f"sim_tree_{tree}_gt"))
    r = match_clusters([], gt, 0.08, roi=roi)             # raises if a marker is outside
    assert sum(m.fn_points for m in r.paper.values()) == len(gt)
