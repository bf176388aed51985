"""Scoring the map's instances against ground truth: the paper's matching rules, failure kinds by hand-built
cases, the precision-recall curve and the files a run writes."""
from __future__ import annotations

import csv
import json

import numpy as np

from calib.ground_truth import GroundTruth, GTMarker
from pipeline.evaluation import EvaluationOptions, PredictedSymptom, match_clusters
from pipeline.evaluation.instances import (fp_kinds, instance_predictions, missed_kinds, pr_curve,
                                           write_instance_outputs)
from pipeline.mapping.instances import InstanceMap, Observation, Sighting, SymptomInstance, InstanceOptions


def gt_of(*items):
    return GroundTruth("husky/a200_base_footprint",
                       tuple(GTMarker(i, c, np.array(p, dtype=float)) for i, (c, p) in enumerate(items)))


def inst(iid, c, p, scores, views=None, misses=()):
    """An instance sighted once per score (views 0, 1, ... unless given), at p."""
    views = views if views is not None else list(range(len(scores)))
    sightings = [Sighting(v, Observation(c, s, np.array(p, float), np.eye(3) * 1e-4)) for v, s in zip(views, scores)]
    i = SymptomInstance(iid, sightings, set(misses))
    i.refresh(InstanceOptions(), {0, 1})
    return i


GT = gt_of((0, (0.0, 0, 0)), (1, (1.0, 0, 0)), (0, (2.0, 0, 0)), (1, (3.0, 0, 0)), (0, (5.0, 0, 0)))


def test_fp_kinds_hand_built():
    preds = [PredictedSymptom(0, np.array([0.02, 0, 0])),    # TP of GT 0
             PredictedSymptom(0, np.array([0.17, 0, 0])),    # fragment: GT 0 already matched
             PredictedSymptom(0, np.array([2.15, 0, 0])),    # displaced: GT 2 matched by nothing
             PredictedSymptom(0, np.array([1.05, 0, 0])),    # wrong class: only a canker near
             PredictedSymptom(1, np.array([7.0, 0, 0]))]     # nothing near
    r = match_clusters(preds, GT, 0.10)
    assert fp_kinds(r, GT) == {"fragment": 1, "displaced": 1, "wrong_class": 1, "nothing_near": 1}


def test_missed_kinds_hand_built():
    a = inst(0, 0, (0.0, 0, 0), [0.9])                    # finds GT 0
    # GT 2 is missed: its sighting was fused into an instance that stands for GT 0 (merged away)
    merged = inst(1, 0, (0.03, 0, 0), [0.9])
    merged.sightings.append(Sighting(3, Observation(0, 0.5, np.array([2.0, 0, 0]), np.eye(3))))
    weak = inst(2, 1, (3.0, 0, 0), [0.3], misses=[1, 2, 3])  # GT 3 seen but below the confidence
    layer = [a, merged, weak]
    reported = [i for i in layer if i.existence >= 0.5]
    assert weak not in reported
    r = match_clusters(instance_predictions(reported), GT, 0.10)
    # merged's fused centre is at (0.03): with a large-covariance far sighting it stays near GT 0
    got = missed_kinds(r, layer, reported, GT)
    assert got == {"never_seen": 2, "seen_not_fused": 1, "merged_away": 1}   # GT 1 and GT 4: never seen


def test_pr_curve_runs_from_the_surest_instance_to_all():
    layer = [inst(0, 0, (0.0, 0, 0), [0.9, 0.9]), inst(1, 1, (1.0, 0, 0), [0.6]), inst(2, 0, (7.0, 0, 0), [0.4])]
    curve = pr_curve(layer, GT, 0.10)
    assert [p.instances for p in curve] == [1, 2, 3]
    assert curve[0].precision_paper > 0 and curve[-1].precision_strict < curve[1].precision_strict
    assert curve[-1].recall_paper == curve[1].recall_paper


def test_run_outputs(tmp_path):
    layer = InstanceMap()
    layer.instances = [inst(0, 0, (0.0, 0, 0), [0.9, 0.8]), inst(1, 1, (1.02, 0, 0), [0.3])]
    opts = EvaluationOptions(instance_min_confidence=0.5)
    clusters = [PredictedSymptom(0, np.array([0.0, 0, 0])), PredictedSymptom(0, np.array([0.15, 0, 0]))]
    s = write_instance_outputs(tmp_path, layer, GT, opts, {0: "shepherds_crook", 1: "canker"}, True, clusters)
    rows = list(csv.DictReader(open(tmp_path / "instances.csv")))
    assert [r["reported"] for r in rows] == ["1", "0"]
    assert rows[0]["class_name"] == "shepherds_crook" and rows[0]["views_seen"] == "0 1"
    pr = list(csv.DictReader(open(tmp_path / "instances_pr.csv")))
    assert len(pr) == 2 and (tmp_path / "plots" / "instances_pr.png").stat().st_size > 0
    on_disk = json.loads((tmp_path / "instances_eval.json").read_text())
    assert on_disk["reported"] == 1 and set(on_disk["instances_scores"]) == {"t=0.10", "t=0.08"}
    assert on_disk["clusters_scores"]["t=0.10"]["false_positives"]["fragment"] == 1
    assert s["instances_scores"]["t=0.10"]["median_position_error_m"] == 0.0


def test_the_pr_plot_of_a_run_with_nothing_to_score_says_so_without_a_warning(tmp_path):
    """No curve (no instance, no ground truth): the plot is still written, with a line saying why it is empty,
    and matplotlib's "No artists with labels found to put in legend" warning (seen in the suite) is not raised."""
    import warnings

    from pipeline.evaluation.instances import plot_pr
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        out = plot_pr(tmp_path / "pr.png", [], min_existence=0.5, radius_m=0.10, simulated=True)
    assert out.exists() and out.stat().st_size > 0
