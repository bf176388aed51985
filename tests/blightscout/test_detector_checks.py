"""The detector is checked before anything moves: doctor loads it (a model's whole contract) and names it; the
SIMULATED oracle is refused with real cameras, at doctor and at inspect start-up."""
from __future__ import annotations

import json

import numpy as np
import pytest

from blightscout.app import check_detector, run_inspection
from blightscout.cli import main
from blightscout.config import load_config
from blightscout.config_loader import ConfigError
from pipeline.perception.perception import make_detector
from tests.pipeline.perception.onnx_graphs import constant_yolo_graph

REAL_CAMERAS = {"drivers": {"cameras": "harvesters", "arm": "simulated", "trigger": "fake"},
                "scene": {"roi_min_m": [-0.6, -1.4, 0.1], "roi_max_m": [0.6, -0.6, 2.0]},
                "workspace": {"n_samples": 20000}}


def test_the_oracle_is_refused_with_real_cameras_and_other_detectors_are_not():
    cfg = load_config(None, REAL_CAMERAS)
    with pytest.raises(ConfigError, match=r"perception.detector = 'oracle' is the SIMULATED oracle.*--model"):
        check_detector(cfg, make_detector(cfg.perception))
    none = load_config(None, REAL_CAMERAS | {"perception": {"detector": "none"}})
    check_detector(none, make_detector(none.perception))
    sim = load_config(None, {})
    check_detector(sim, make_detector(sim.perception))


def test_inspect_with_real_cameras_and_the_oracle_fails_before_any_device(tmp_path, monkeypatch):
    monkeypatch.setenv("BLIGHTSCOUT_CACHE_DIR", str(tmp_path / "cache"))
    cfg = load_config(None, REAL_CAMERAS)
    with pytest.raises(ConfigError, match="SIMULATED oracle"):
        run_inspection(cfg, tmp_path, progress=False, on_fault=None)
    st = json.loads((tmp_path / "run.json").read_text())
    assert st["state"] == "failed" and "SIMULATED oracle" in st["reason"]
    assert not (tmp_path / "recording.mcap").exists()           # the drivers never started


@pytest.mark.slow
def test_doctor_loads_the_model_and_fails_one_without_class_names(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("BLIGHTSCOUT_CACHE_DIR", str(tmp_path / "cache"))
    rows = np.zeros((1, 300, 38), np.float32)
    protos = np.zeros((1, 32, 64, 64), np.float32)
    good = constant_yolo_graph(tmp_path / "good.onnx", rows, protos, (256, 256),
                               {"end2end": "True", "names": "{0: 'crook', 1: 'canker'}"})
    bad = constant_yolo_graph(tmp_path / "nonames.onnx", rows, protos, (256, 256), {"end2end": "True"})
    base = ["doctor", "--set", "drivers.arm='simulated'", "--set", "perception.detector='model'"]
    assert main([*base, "--set", f"perception.yolo.model_path='{good}'"]) == 0
    line = [ln for ln in capsys.readouterr().out.splitlines() if "] detector" in ln][0]
    assert "[OK" in line and f"model {good} (YOLO-seg end2end" in line
    assert main([*base, "--set", f"perception.yolo.model_path='{bad}'"]) == 1
    line = [ln for ln in capsys.readouterr().out.splitlines() if "] detector" in ln][0]
    assert "[FAIL]" in line and "nonames.onnx" in line and "metadata 'names' is missing" in line
