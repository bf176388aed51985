"""Config loading: the embedded default, file over default, flags over file, and one clear error per problem."""
from __future__ import annotations

from dataclasses import dataclass, field

import pytest

from blightscout.config import FIELD_EXAMPLE, ConfigError, load_config, parse_override
from blightscout.config_loader import from_dict, to_toml


def test_embedded_default_is_the_simulated_semantic_inspection():
    cfg = load_config()
    assert cfg.run.planner == "semantic" and cfg.run.viewpoints == 30
    assert cfg.drivers.cameras == "sim" and cfg.drivers.trigger == "fake"
    assert cfg.sim.tree == 1
    assert cfg.bus.hub.startswith("tcp/127.0.0.1:")


def test_file_then_flags_override(tmp_path):
    f = tmp_path / "setup.toml"
    f.write_text("[run]\nviewpoints = 12\nplanner = 'volumetric'\n")
    cfg = load_config(f, parse_override("run.viewpoints=7"))
    assert cfg.run.viewpoints == 7 and cfg.run.planner == "volumetric"
    assert "setup.toml" in cfg.source


@pytest.mark.parametrize("text, expected", [
    ("[run]\nviewpionts = 3\n", r"setup.toml: \[run\]: unknown key viewpionts"),
    ("[runn]\nx = 1\n", r"setup.toml: unknown section \[runn\]"),
    ("[run]\nviewpoints = 'many'\n", r"\[run\].viewpoints: expected an integer, got 'many'"),
    ("[run]\nspeed_scale = 1.5\n", r"\[run\]: speed_scale: must be in \(0, 1\]"),
    ("[run]\nplanner = 'greedy'\n", r"\[run\].planner: must be one of"),
    ("[sim]\ntree = 9\n", r"\[sim\]: tree: must be 1-5"),
    ("[bus]\nmode = 'server'\n", r"\[bus\].mode: must be one of"),
    ("[run\n", r"setup.toml: not valid TOML"),
    ("[run]\ncapture_timeout_s = -1\n", r"\[run\]: capture_timeout_s: must be >= 0"),
    ("[run]\ncapture_retriggers = 0\n", r"\[run\]: capture_retriggers: must be >= 1"),
    ("[run]\ncapture_delivery_timeout_s = 0\n", r"\[run\]: capture_delivery_timeout_s: must be > 0 s"),
    ("[run]\noutputs_nice = 20\n", r"\[run\]: outputs_nice: must be 0-19, got 20"),
])
def test_bad_config_is_one_clear_error_naming_file_and_key(tmp_path, text, expected):
    f = tmp_path / "setup.toml"
    f.write_text(text)
    with pytest.raises(ConfigError, match=expected):
        load_config(f)


def test_missing_file_is_named(tmp_path):
    with pytest.raises(ConfigError, match="no such config file"):
        load_config(tmp_path / "absent.toml")


def test_override_syntax():
    assert parse_override("mapping.resolution_m=0.02") == {"mapping": {"resolution_m": 0.02}}
    assert parse_override("run.name=field-day") == {"run": {"name": "field-day"}}
    with pytest.raises(ConfigError, match="section.key=value"):
        parse_override("nonsense")


def test_resolved_config_round_trips_through_toml(tmp_path):
    cfg = load_config()
    f = tmp_path / "resolved.toml"
    f.write_text(cfg.to_toml())
    again = load_config(f)
    assert again.to_toml().splitlines()[1:] == cfg.to_toml().splitlines()[1:]


def test_field_example_loads():
    cfg = load_config(FIELD_EXAMPLE)
    assert cfg.drivers.arm == "xarm" and cfg.drivers.cameras == "harvesters" and cfg.drivers.trigger == "serial"


@dataclass
class Inner:
    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass
class Outer:
    inner: Inner = field(default_factory=Inner)
    names: list[str] = field(default_factory=list)


def test_nested_dataclass_types():
    o = from_dict(Outer, {"inner": {"xyz": [1, 2, 3]}, "names": ["a"]}, "t")
    assert o.inner.xyz == (1.0, 2.0, 3.0)
    with pytest.raises(ConfigError, match=r"t.inner.xyz: expected 3 values"):
        from_dict(Outer, {"inner": {"xyz": [1, 2]}}, "t")
    assert "[inner]" in to_toml(o)


def test_simulated_runs_keep_the_network_detections_masks_and_the_field_keeps_the_papers_thresholds():
    """The shipped network's score is its class map's peak probability, so a mask threshold above the paper's
    score threshold 0.3 keeps detections with empty masks that are never placed in the map (issue 33): the
    simulation default has mask <= 0.3 and a score threshold below it; the field default keeps the paper's
    0.3 / 0.5 for a real YOLO-seg export."""
    from blightscout.config import FIELD_DEFAULT, load_config

    sim = load_config(None, {"perception": {"detector": "model"}}).perception.yolo
    assert sim.score_threshold <= sim.mask_threshold <= 0.3
    field = load_config(FIELD_DEFAULT).perception.yolo
    assert (field.score_threshold, field.mask_threshold) == (0.3, 0.5)


def test_a_simulated_run_with_detector_model_gets_the_shipped_network_a_real_camera_does_not():
    """`inspect --detector model` in simulation runs the network installed with the package; with real cameras
    no default is taken (that network never saw a real image) and the path stays empty (one-line error later)."""
    from blightscout.config import load_config
    from models import SIM_SYMPTOM_DETECTOR

    cfg = load_config(None, {"perception": {"detector": "model"}})
    assert cfg.perception.yolo.model_path == str(SIM_SYMPTOM_DETECTOR) and SIM_SYMPTOM_DETECTOR.is_file()
    own = load_config(None, {"perception": {"detector": "model", "yolo": {"model_path": "/m/own.onnx"}}})
    assert own.perception.yolo.model_path == "/m/own.onnx"  # a configured model is never replaced
    field = load_config(None, {"drivers": {"cameras": "harvesters"}, "perception": {"detector": "model"}})
    assert field.perception.yolo.model_path == ""
    assert load_config(None, {}).perception.yolo.model_path == ""  # the oracle needs none


def test_the_capture_waits_come_from_run_and_the_request_outlasts_the_service():
    """[run]'s capture keys reach the loop; 0 = the setup's default per-trigger wait (simulated cameras render on
    this machine's CPU: a long one; real cameras: a short one); the request's deadline covers every trigger."""
    from pipeline.inspection import SIMULATED_CAPTURE_TIMEOUT_S, LoopOptions, options_from_run

    run = load_config(None, parse_override("run.capture_retriggers=2")).run
    sim, real = options_from_run(run, None, simulated=True), options_from_run(run, None, simulated=False)
    assert sim.capture_timeout_s == SIMULATED_CAPTURE_TIMEOUT_S and real.capture_timeout_s == LoopOptions.capture_timeout_s
    assert sim.capture_reply_timeout_s == 3 * SIMULATED_CAPTURE_TIMEOUT_S + run.capture_reply_margin_s
    run = load_config(None, {"run": {"capture_timeout_s": 7.5, "capture_delivery_timeout_s": 2.0}}).run
    o = options_from_run(run, None, simulated=True)
    assert (o.capture_timeout_s, o.capture_delivery_timeout_s) == (7.5, 2.0)
    assert o.capture_reply_timeout_s > (o.capture_retriggers + 1) * o.capture_timeout_s


# ---- errors name the layer that brought the bad value in -------------------------------------------------
def test_a_bad_flag_value_is_blamed_on_the_flag_not_on_the_embedded_default():
    from blightscout.config import set_layer

    with pytest.raises(ConfigError) as e:
        load_config(None, [("--views", {"run": {"viewpoints": -1}})])
    assert str(e.value) == "--views: [run]: viewpoints: must be >= 1, got -1"
    with pytest.raises(ConfigError) as e:
        load_config(None, [set_layer("run.viewpoints=abc")])
    assert str(e.value) == "--set run.viewpoints: [run].viewpoints: expected an integer, got 'abc'"
    with pytest.raises(ConfigError, match=r"^--set run\.viewpionts: \[run\]: unknown key viewpionts"):
        load_config(None, [set_layer("run.viewpionts=3")])
    with pytest.raises(ConfigError, match=r"^--set runn\.x: unknown section runn"):
        load_config(None, [set_layer("runn.x=1")])
    with pytest.raises(ConfigError, match=r"^command line: \[run\]"):       # a plain dict: one unnamed layer
        load_config(None, {"run": {"viewpoints": 0}})


def test_the_layer_of_the_bad_value_is_blamed_among_good_ones(tmp_path):
    from blightscout.config import set_layer

    f = tmp_path / "setup.toml"
    f.write_text("[run]\nviewpoints = 12\n")
    good = [set_layer("run.viewpoints=7"), ("--views", {"run": {"viewpoints": 5}})]
    assert load_config(f, good).run.viewpoints == 5                        # the last flag wins
    with pytest.raises(ConfigError, match=r"^--speed-scale: \[run\]: speed_scale"):
        load_config(f, [*good, ("--speed-scale", {"run": {"speed_scale": 2.0}})])
    with pytest.raises(ConfigError, match=r"^--set sim\.tree: \[sim\]: tree"):   # a later good flag: still it
        load_config(f, [set_layer("sim.tree=9"), *good])
    with pytest.raises(ConfigError, match=r"^--tree: \[sim\]: tree"):             # earlier good ones: the bad one
        load_config(f, [set_layer("sim.tree=2"), set_layer("sim.seed=4"), ("--tree", {"sim": {"tree": 7}})])
    # one flag may need another: each alone is half a box
    roi = [set_layer("scene.roi_min_m=[0,0,0]"), set_layer("scene.roi_max_m=[1,1,1]")]
    assert load_config(f, roi).scene.roi_max_m == [1.0, 1.0, 1.0]
    with pytest.raises(ConfigError, match=r"^--set scene\.roi_min_m: \[scene\]: roi_min_m, roi_max_m: give both"):
        load_config(f, roi[:1])


def test_a_bad_value_in_the_file_is_reported_even_when_a_flag_overrides_it(tmp_path):
    from blightscout.config import set_layer

    f = tmp_path / "setup.toml"
    f.write_text("[run]\nviewpoints = 'many'\n")
    for flags in ([("--views", {"run": {"viewpoints": 3}})], [set_layer("run.viewpoints=3")]):
        with pytest.raises(ConfigError) as e:
            load_config(f, flags)
        assert str(e.value) == f"{f}: [run].viewpoints: expected an integer, got 'many'"


def test_the_reporting_confidence_is_the_detectors_own_unless_the_user_sets_one():
    """[evaluation] instance_min_confidence = "auto" (the default) resolves to the value stored beside the
    detector's score calibration (the shipped network's differs from the oracle's), a number is kept, anything
    else is one clear error; unresolved (no detector known) it reports at 0.5."""
    from pipeline.evaluation.config import EvaluationOptions
    from pipeline.perception.score_calibration import detector_reporting_confidence

    net = load_config(None, {"perception": {"detector": "model"}})
    own = detector_reporting_confidence(net.perception)
    assert own is not None and net.evaluation.instance_min_confidence == own
    oracle = load_config(None, {})
    assert oracle.evaluation.instance_min_confidence == (detector_reporting_confidence(oracle.perception) or 0.5)
    assert own != oracle.evaluation.instance_min_confidence
    user = load_config(None, {"perception": {"detector": "model"}, "evaluation": {"instance_min_confidence": 0.55}})
    assert user.evaluation.instance_min_confidence == 0.55
    with pytest.raises(ConfigError, match='instance_min_confidence: must be "auto" or a number in'):
        load_config(None, {"evaluation": {"instance_min_confidence": "high"}})
    assert EvaluationOptions().reporting_confidence == 0.5
    assert EvaluationOptions().resolved(0.7).reporting_confidence == 0.7
    assert EvaluationOptions(instance_min_confidence=0.6).resolved(0.7).reporting_confidence == 0.6
