"""Named profiles of the SIMULATED oracle's noise model: loaded from [perception] oracle_profile, the
calibrated one changes the oracle's behaviour in the direction the network calibration found, an unknown name
is one clear error line."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pipeline.perception import PerceptionConfig
from pipeline.perception.detection import DetectionContext
from pipeline.perception.oracle import OracleDetector, OracleOptions
from pipeline.perception.oracle_profiles import ORACLE_PROFILES, apply_oracle_profile

ROOT = Path(__file__).resolve().parents[3]


def test_default_profile_is_the_hand_set_options():
    assert PerceptionConfig().oracle_profile == "default"
    assert PerceptionConfig().oracle == OracleOptions()


def test_calibrated_profile_loads_from_config_and_sets_its_fields():
    from blightscout.config import load_config

    cfg = load_config(None, {"perception": {"oracle_profile": "network-calibrated"}})
    calibrated = ORACLE_PROFILES["network-calibrated"]
    assert calibrated, "the calibrated profile lists its fitted fields"
    for key, value in calibrated.items():
        assert getattr(cfg.perception.oracle, key) == value, key
    # an explicit non-default [perception.oracle] value wins; re-applying the profile changes nothing
    cfg2 = load_config(None, {"perception": {"oracle_profile": "network-calibrated",
                                             "oracle": {"fp_rate_per_image": 0.05}}})
    assert cfg2.perception.oracle.fp_rate_per_image == 0.05
    assert apply_oracle_profile(cfg.perception.oracle, "network-calibrated") == cfg.perception.oracle


def _scene(depth_m: float, class_id: int) -> tuple[np.ndarray, DetectionContext]:
    """A 160 x 120 processing image: one 20 x 20 px symptom (id 3) at the centre, bark everywhere else."""
    ids = np.full((120, 160), -1, np.int64)
    ids[50:70, 70:90] = 3
    depth = np.full(ids.shape, depth_m, np.float32)
    ctx = DetectionContext(depth_m=depth, instance_ids=ids, instance_classes={3: class_id}, fx=150.0, fy=150.0,
                           cx=80.0, cy=60.0, full_width=720)
    return np.zeros((120, 160, 3), np.uint8), ctx


def _rates(options: OracleOptions, depth_m: float, class_id: int, draws: int = 300) -> tuple[float, float]:
    """(share of draws detecting the symptom as its class, false positives per image) of the oracle on `_scene`."""
    img, ctx = _scene(depth_m, class_id)
    det = OracleDetector(options)
    hits = fps = 0
    for _ in range(draws):
        out = det.detect(img, ctx)
        hits += any(d.instance_id == 3 and d.class_id == class_id for d in out)
        fps += sum(d.instance_id is None for d in out)
    return hits / draws, fps / draws


# the direction the calibration measured (docs/results/oracle_calibration_2026-12-16.md): the network finds
# crooks far less often than the default oracle at every distance, cankers more often up to ~0.8 m and much less
# beyond, and makes about three times the false positives per image
@pytest.mark.parametrize("class_id, depth_m, calibrated_finds_more", [(0, 0.4, False), (1, 0.7, True),
                                                                      (1, 0.95, False)])
def test_calibrated_profile_changes_the_oracle_in_the_measured_direction(class_id, depth_m, calibrated_finds_more):
    p_default, fp_default = _rates(PerceptionConfig().oracle, depth_m, class_id)
    p_cal, fp_cal = _rates(PerceptionConfig(oracle_profile="network-calibrated").oracle, depth_m, class_id)
    if calibrated_finds_more:
        assert p_cal > p_default + 0.05, (p_cal, p_default)
    else:
        assert p_cal < p_default - 0.05, (p_cal, p_default)
    assert fp_cal > fp_default + 0.3, (fp_cal, fp_default)


def test_unknown_profile_is_one_clear_error_line(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(ROOT), BLIGHTSCOUT_CACHE_DIR=str(tmp_path / "cache"))
    r = subprocess.run([sys.executable, "-m", "blightscout.cli", "config", "show", "--set",
                        "perception.oracle_profile=calibrated"], cwd=tmp_path, env=env, capture_output=True,
                       text=True, timeout=120)
    err = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode != 0 and len(err) == 1, r.stderr
    assert "Traceback" not in r.stderr
    for needle in ("oracle_profile", "'calibrated'", "network-calibrated"):
        assert needle in err[0], err[0]


def test_outputs_name_a_non_default_profile():
    from pipeline.perception.perception import detector_description, make_detector

    assert "profile" not in detector_description(make_detector(PerceptionConfig()))
    text = detector_description(make_detector(PerceptionConfig(oracle_profile="network-calibrated")))
    assert "SIMULATED" in text and "profile 'network-calibrated'" in text
