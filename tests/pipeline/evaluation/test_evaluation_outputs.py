"""Bus messages and grower outputs built from decisions and evaluations."""
from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from calib.ground_truth import GroundTruth, GTMarker
from pipeline.evaluation import PredictedSymptom, ViewpointMetrics, match_clusters
from pipeline.evaluation.messages import metrics_to_msg
from pipeline.evaluation.symptoms import symptoms_feature_collection, write_symptoms_csv, write_symptoms_json

GT = GroundTruth("husky/a200_base_footprint", (GTMarker(7, 0, np.zeros(3)), GTMarker(8, 1, np.array([1.0, 0, 0]))))
PRED = [PredictedSymptom(0, np.array([0.02, 0.0, 0.0]), 5, 0.6, 0.9), PredictedSymptom(1, np.array([3.0, 0, 0]))]


def test_metrics_message_round_trip():
    from bus import messages as m
    r = match_clusters(PRED, GT, 0.1)
    msg = metrics_to_msg(ViewpointMetrics(3, 12.5, 100, 900, 12.25), r, stamp_ns=123, timings_s={"planning": 0.05})
    back = m.Metrics.FromString(msg.SerializeToString())
    assert (back.viewpoint, back.occupied, back.free, back.total) == (3, 100, 900, 1000)
    assert back.coverage_percent == pytest.approx(12.25)
    assert [c.class_id for c in back.classes] == [0, 1]
    assert back.classes[0].f1 == pytest.approx(1.0) and back.classes[1].f1 == 0.0
    assert back.classes[0].strict_f1 == pytest.approx(1.0)
    assert back.mean_f1 == pytest.approx(0.5)
    assert back.timings[0].phase == "planning"


def test_symptoms_csv_and_json(tmp_path):
    r = match_clusters(PRED, GT, 0.1)
    p = write_symptoms_csv(tmp_path / "symptoms.csv", PRED, r)
    rows = list(csv.DictReader(open(p, newline="")))
    assert rows[0]["class_name"] == "shepherds_crook" and rows[0]["gt_marker_id"] == "7"
    assert float(rows[0]["x_m"]) == pytest.approx(0.02) and rows[0]["voxel_count"] == "5"
    assert rows[1]["gt_marker_id"] == ""
    j = json.loads(write_symptoms_json(tmp_path / "symptoms.json", PRED, GT.frame_id, r).read_text())
    assert j["type"] == "FeatureCollection" and j["frame_id"] == GT.frame_id
    assert j["features"][0]["geometry"]["coordinates"] == [0.02, 0.0, 0.0]
    assert j["features"][1]["properties"]["mean_confidence"] is None      # unknown stays null, not NaN
    assert symptoms_feature_collection([], "map")["features"] == []
