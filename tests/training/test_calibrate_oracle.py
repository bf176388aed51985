"""training/calibrate_oracle.py: the SIMULATED oracle measured beside the shipped network on a tiny held-out
sample (real renders, the real ONNX Runtime runner), the matching rule on hand-made detections, and the fit on
synthetic sightings whose 'network' has a known distance cut-off."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from pipeline.perception.detection import Detection
from training.calibrate_oracle import CalibrationOptions, InstanceRecord, fit_oracle, main, match


def test_tiny_held_out_sample_produces_the_side_by_side_table(tmp_path, capsys):
    out = tmp_path / "cal"
    rc = main(["--trees", "1016", "--views", "1", "--close-views", "1", "--oracle-draws", "2", "--out", str(out)])
    assert rc == 0
    md = (out / "oracle_calibration.md").read_text()
    assert "SIMULATED" in md
    assert "| band | instances | network | default | network-calibrated |" in md
    for band in ("0.1-0.2 m", "0.2-0.3 m", "0.3-0.5 m", "0.5-0.8 m", "> 0.8 m"):
        assert f"| {band} |" in md
    res = json.loads((out / "oracle_calibration.json").read_text())
    assert res["images"] == 2 and res["instances"] > 0
    assert set(res["fp_per_image"]) == {"network", "default", "network-calibrated"}
    for row in res["tables"]["distance"]["all"]:
        for m in ("network", "default", "network-calibrated"):
            assert row[m] is None or 0.0 <= row[m] <= 1.0
    assert (out / "oracle_calibration.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_training_trees_and_unknown_profiles_are_refused_with_one_line(tmp_path, capsys):
    assert main(["--trees", "1003", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "1003" in err[0] and "training trees" in err[0]
    assert main(["--profiles", "default,nope", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "'nope'" in err[0]
    assert not (tmp_path / "x").exists()


def _det(cls: int, x1: int, y1: int, mask: np.ndarray) -> Detection:
    h, w = mask.shape
    return Detection(cls, "c", 0.9, np.array([x1, y1, x1 + w, y1 + h], float), mask)


def test_match_counts_coverage_of_the_instances_class_and_false_positives():
    ids = np.full((40, 40), -1, np.int64)
    ids[0:10, 0:10] = 1     # a crook, 100 px
    ids[20:30, 20:30] = 2   # a canker, 100 px
    ids[35:37, 35:37] = 3   # a crook too small to count (4 px < min_px)
    classes = {1: 0, 2: 1, 3: 0}
    dets = [_det(0, 0, 0, np.ones((6, 10), bool)),     # covers 60 % of crook 1: found
            _det(0, 20, 20, np.ones((10, 10), bool)),  # crook-class on the canker: a false positive
            _det(1, 20, 20, np.ones((4, 10), bool)),   # canker 40 % covered: not found (< 0.5)
            _det(1, 12, 12, np.ones((3, 3), bool))]    # on nothing: a false positive
    found, fp = match(dets, ids, classes, min_px=20, min_coverage=0.5)
    assert found == {1: True, 2: False}
    assert fp == 2


def test_fit_follows_a_network_that_stops_detecting_beyond_half_a_metre():
    rng = np.random.default_rng(0)
    records = []
    for k in range(600):
        z = float(rng.uniform(0.15, 1.1))
        cls = k % 2
        p_true = (0.9 if cls else 0.3) / (1 + math.exp((z - 0.5) / 0.05))
        records.append(InstanceRecord(1016, k, 1, cls, 800, z, 5.0, 20.0, 8000.0, z, 0.05,
                                      bool(rng.uniform() < p_true)))
    fitted = fit_oracle(records, network_fp_per_image=0.8, n_images=600)
    assert fitted["distance_half_m"] < 0.65
    crook, canker = fitted["p_detect_max_by_class"]
    assert crook < canker
    assert 0.0 <= fitted["fp_rate_per_image"] <= 0.8


def test_options_refuse_bad_coverage():
    with pytest.raises(ValueError, match="min_coverage"):
        CalibrationOptions(min_coverage=0.0)
