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


def test_detection_records_are_placed_again_and_labelled(tmp_path):
    """A recorded view's detection records (what --harness --dump keeps) give the observation the placement
    gives, with a calibration's evidence; instances_calibrate labels a detection real when its box shows a
    GT symptom of its class, and a bark blob not."""
    import pickle
    from types import SimpleNamespace

    from benchmarks.instances_calibrate import labelled_scores
    from benchmarks.instances_replay import replace_view
    from pipeline.perception.observation import ObservationOptions, place_box

    fx, B = 340.0, 0.06
    disp = np.full((20, 20), fx * B / 0.5, np.float32)
    ids = np.full((20, 20), -1, np.int32)
    ids[5:15, 5:15] = 0
    mask = np.ones((20, 20), bool)
    dets = [{"class_id": 0, "score": 0.7, "box": (100, 80, 120, 100), "mask": mask, "disparity": disp, "ids": ids},
            {"class_id": 0, "score": 0.4, "box": (200, 80, 220, 100), "mask": mask, "disparity": disp,
             "ids": np.full((20, 20), -1, np.int32)}]
    records = {"intrinsics": (fx, fx, 223.5, 167.5), "size": (448, 336), "baseline_m": B, "T_map_rect": np.eye(4),
               "detections": dets}
    obs = replace_view(records, ObservationOptions(), lambda c, s: 0.9)
    ref = place_box(0, 0.7, (100, 80, 120, 100), mask, disp, SimpleNamespace(fx=fx, fy=fx, cx=223.5, cy=167.5), B,
                    np.eye(4))
    assert len(obs) == 2 and np.allclose(obs[0].position_m, ref.position_m) and obs[0].evidence == 0.9
    gt = GroundTruth("map", (GTMarker(0, 0, np.array([0.0, 0.0, 0.5])),))
    path = tmp_path / "tree0" / "volumetric" / "run_1" / "views.pkl"
    path.parent.mkdir(parents=True)
    path.write_bytes(pickle.dumps({"views": [(0, obs, None, [None, None], records)], "ground_truth": gt}))
    s, y = labelled_scores([path])[0]
    assert list(s) == [0.7, 0.4] and list(y) == [1.0, 0.0]
