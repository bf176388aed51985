"""The offline replay of the instance layer (benchmarks/instances_replay.py) on a synthetic record: it rebuilds
the layer the recorded views give and sorts every failure into its kind."""
from __future__ import annotations

import numpy as np

from benchmarks.instances_replay import diagnose, replay_layer
from calib.ground_truth import GroundTruth, GTMarker
from pipeline.mapping.instances import InstanceOptions, Observation


def _obs(p, class_id=0, score=0.8) -> Observation:
    return Observation(class_id, score, np.asarray(p, float), np.eye(3) * 0.015 ** 2, None, 50)


def test_replay_and_failure_kinds():
    """Three GT symptoms: A seen twice (found), B never observed, C observed once 0.2 m off (a displaced
    observation: a false positive near C and C missed as fused beyond t), plus a weak sighting nowhere near
    anything (below the reporting confidence: neither reported nor a miss)."""
    gt = GroundTruth("map", (GTMarker(0, 0, np.array([0.0, -1.0, 1.0])), GTMarker(1, 1, np.array([0.3, -1.0, 1.0])),
                             GTMarker(2, 0, np.array([-0.3, -1.0, 1.2]))))
    rec = {"views": [(0, [_obs([0.0, -1.0, 1.0]), _obs([-0.3, -1.0, 1.4])], None, [0, 2]),
                     (1, [_obs([0.005, -1.0, 1.0]), _obs([1.0, -1.0, 0.5], score=0.15)], None, [0, None])],
           "grid": None}
    layer = replay_layer(rec, InstanceOptions(), use_grid=False)
    assert len(layer.instances) == 3
    r = diagnose(layer, gt, 0.5)
    assert r["reported"] == 2 and r["gt"] == 3
    assert r["fp"] == {"fragment": 0, "displaced": 1, "wrong_class": 0, "nothing_near": 0}
    assert r["missed"] == {"never_observed": 1, "below_confidence": 0, "fused_beyond_t": 1, "other_class_only": 0}
    assert [fp[5] for fp in r["fp_list"]] == [0.2]
