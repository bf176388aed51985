"""Evaluation results as bus messages."""
from __future__ import annotations

import numpy as np
import pytest

from calib.ground_truth import GroundTruth, GTMarker
from pipeline.evaluation import PredictedSymptom, ViewpointMetrics, match_clusters
from pipeline.evaluation.messages import metrics_to_msg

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
