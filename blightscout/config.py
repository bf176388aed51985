"""The application's configuration: one TOML file per setup, validated into dataclasses.

Each package owns the options dataclass of its part (documented fields, ranges checked in `__post_init__`);
this module only names the sections and composes them:

    [run]        RunConfig (below)             [bus]        bus.session.BusConfig
    [drivers]    DriversConfig (below)         [robot]      robot_model.config.RobotConfig
    [sim]        SimConfig (below)             [arm]        drivers.xarm_arm.XArmConfig
    [mobile_base] drivers.base.BaseConfig (the mobile base: none, the SIMULATED Husky, or a Husky A200)
    [scene]      SceneConfig (below): ROI box and ground truth
    [workspace]  robot_model.config.ReachabilityOptions (the cached reachability map)
    [trigger]    drivers.trigger_board.TriggerBoardConfig
    [cameras]    drivers.stereo_camera.StereoCameraConfig
    [perception] pipeline.perception.config.PerceptionConfig
    [mapping]    pipeline.mapping.config.MapConfig
    [planning]   pipeline.planning.config.PlanningConfig
    [evaluation] pipeline.evaluation.config.EvaluationConfig
    [recorder]   recorder.config.RecorderConfig
    [calib]      calib.config.CalibConfig (stereo, hand-eye, marker survey, live capture)
    [ros2]       bus.ros2.node.Ros2Config (the live ROS 2 face over rmw_zenoh: --ros2)

`load_config(path, overrides)` reads one embedded base — the simulation default (`configs/sim_default.toml`),
or for a field setup the field defaults (`configs/field_default.toml`; see `choose_base`) — merges the file over
it, then the CLI overrides; an unknown section or key, a wrong type or an out-of-range value is one ConfigError
naming where the bad value came from (the file, or the flag: `--views`, `--set run.viewpoints`) and the key.
The file is checked over the base before the flags, so its bad value is reported even when a flag overrides it.
`config_layers` gives the layers (base, file, one per flag) so that `blightscout config show` can say where
each value came from.
"""
from __future__ import annotations

import importlib
import pathlib
import tomllib
from dataclasses import dataclass, field
from typing import Any, Literal

from blightscout.config_loader import ConfigError, from_dict, merge, to_toml

CONFIG_DIR = pathlib.Path(__file__).resolve().parent / "configs"
DEFAULT_CONFIG = CONFIG_DIR / "sim_default.toml"
FIELD_DEFAULT = CONFIG_DIR / "field_default.toml"
FIELD_EXAMPLE = CONFIG_DIR / "field_example.toml"
BASES = {"sim": DEFAULT_CONFIG, "field": FIELD_DEFAULT}


@dataclass
class RunConfig:
    """What one inspection run does.

    Fields:
        name: label of the run directory `<output_dir>/<timestamp>-<name>`.
        output_dir: where run directories are created.
        viewpoints: the view budget (the first observation from the start pose counts as viewpoint 0).
        planner: "baseline", "volumetric", "semantic" (the paper's) or "informative" (ours: detection-aware NBV,
            pipeline/planning/informative.py).
        dry_run: plan and show every viewpoint, move nothing.
        speed_scale: scales the arm's velocity/acceleration/jerk limits, 0 < s <= 1.
        record: write recording.mcap of every topic into the run directory.
        rerun: also write a Rerun recording (viewer.rrd) of the run.
        capture_retries: extra capture requests when one fails (the camera service's answer says why).
        capture_timeout_s: how long the camera service waits for one trigger's pair; 0 = the setup's default
            (60 s with simulated cameras: they render on this machine's CPU, slowly under load; 2 s with real
            cameras, whose pair takes milliseconds). A pair known lost is answered at once, naming the camera.
        capture_retriggers: extra triggers the camera service fires within one request when a pair is lost.
        capture_reply_margin_s: a capture request waits (capture_retriggers + 1) x capture_timeout_s plus this
            for the service's reply (so the service's own answer, a capture or the reason, comes first).
        capture_delivery_timeout_s: after the service acknowledged a capture, how long to wait for its images
            on the bus before asking again.
        seed: added to the seeds of everything random in the run (planner k-means, the simulated oracle
            detector's noise), so that repeated runs differ; 0 keeps the sections' own seeds.
        drivers: "start" (the drivers node of [drivers] runs inside this process, on the run's own bus) or
            "attach" (use drivers already running on [bus] hub: `blightscout drivers`, another host, or
            `blightscout replay FILE --serve`; none start here).
        attach_timeout_s: with drivers = "attach", how long to wait for the drivers' first joint state
            before failing with one line.
        interrupt_outputs_budget_s: after a stop signal (Ctrl-C, SIGTERM), seconds from the signal within which
            the plots are started (the recording, run.json, the CSVs, the map files and report.html are always
            written first); plots that would not fit are left out, listed in run.json ("plots_skipped") and in
            the report, and drawn by `blightscout inspect --resume RUN_DIR`. The default keeps the whole exit
            within 10 s on a busy 2-core machine (benchmarks/stop.py). A second Ctrl-C skips them at once.
        outputs_nice: in a row, the nice increment (0-19) of the one thread that writes each tree's outputs
            behind the next tree (blightscout/row.py), to make it yield the cores to the next tree's inspection;
            Linux only (a thread's own nice value), elsewhere ignored; 0 = the process's priority. Default 0:
            10 did not raise robot-time trees per hour on the 2-core VM and made the outputs 1.1-2.7x slower
            (docs/experiments.md, session 6: the outputs thread niced); it still shares the GIL.
        time_budget_s: a time budget per inspection (per tree in a row), s on the run's clock (metrics.csv Time:
            arm motion executed in simulation, wall-clock on hardware): the loop stops before a view whose
            motion would end past it; 0 = none (the view budget alone bounds the run).
        stop_gain_ratio: the information stop: end the inspection when the planner's expected information gain
            of its best next view stays below this fraction of the inspection's peak for stop_patience planning
            steps in a row (pipeline/planning/early_stop.py); in [0, 1), 0 = off. Planners without a gain
            (baseline) never stop on it.
        stop_patience: planning steps in a row below stop_gain_ratio x peak before the information stop (>= 1).
        overlap: "serial" (capture, compute, plan, move in turn: the paper's loop) or "one_view_behind" (the arm
            moves to view k+1 while view k is processed and view k+2 planned, on the map without view k+1;
            pipeline/overlap.py has the timing model; timing.csv hidden_s, trees.csv robot_s count it).
    """
    name: str = "inspect"
    output_dir: str = "runs"
    viewpoints: int = 30
    planner: Literal["baseline", "volumetric", "semantic", "informative"] = "semantic"
    dry_run: bool = False
    speed_scale: float = 1.0
    record: bool = True
    rerun: bool = False
    capture_retries: int = 2
    capture_timeout_s: float = 0.0
    capture_retriggers: int = 1
    capture_reply_margin_s: float = 5.0          # bus.stereo.CAPTURE_REPLY_MARGIN_S
    capture_delivery_timeout_s: float = 5.0      # bus.stereo.CAPTURE_DELIVERY_TIMEOUT_S
    seed: int = 0
    drivers: Literal["start", "attach"] = "start"
    attach_timeout_s: float = 5.0
    interrupt_outputs_budget_s: float = 5.0
    outputs_nice: int = 0
    time_budget_s: float = 0.0
    stop_gain_ratio: float = 0.0
    stop_patience: int = 2
    overlap: Literal["serial", "one_view_behind"] = "serial"

    def __post_init__(self) -> None:
        from pipeline.overlap import check_mode
        from pipeline.planning.early_stop import EarlyStop

        check_mode(self.overlap)

        EarlyStop(self.time_budget_s, self.stop_gain_ratio, self.stop_patience)   # ValueError naming the key
        if self.interrupt_outputs_budget_s < 0:
            raise ValueError(f"interrupt_outputs_budget_s: must be >= 0, got {self.interrupt_outputs_budget_s}")
        if not 0 <= self.outputs_nice <= 19:
            raise ValueError(f"outputs_nice: must be 0-19, got {self.outputs_nice}")
        if self.attach_timeout_s <= 0:
            raise ValueError(f"attach_timeout_s: must be > 0, got {self.attach_timeout_s}")
        if self.viewpoints < 1:
            raise ValueError(f"viewpoints: must be >= 1, got {self.viewpoints}")
        if not 0.0 < self.speed_scale <= 1.0:
            raise ValueError(f"speed_scale: must be in (0, 1], got {self.speed_scale}")
        if self.capture_retries < 0:
            raise ValueError(f"capture_retries: must be >= 0, got {self.capture_retries}")
        if self.capture_timeout_s < 0:
            raise ValueError(f"capture_timeout_s: must be >= 0 (0 = the setup's default), got {self.capture_timeout_s}")
        if self.capture_retriggers < 1:
            raise ValueError(f"capture_retriggers: must be >= 1, got {self.capture_retriggers}")
        for name in ("capture_reply_margin_s", "capture_delivery_timeout_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: must be > 0 s, got {getattr(self, name)}")


@dataclass
class DriversConfig:
    """Which device implementations the drivers node uses.

    Fields:
        arm: "xarm" (the real arm at [arm] ip), "fake-xarm" (the real SDK against our fake controller on
            127.0.0.N, needs root for port 502), "simulated" (pure in-process arm), or "auto" (fake-xarm when
            port 502 can be bound, else simulated).
        trigger: "serial" (the real board at [trigger] port) or "fake" (the microcontroller emulator on a pty).
        cameras: "harvesters" (FLIR Firefly over GenTL), "sim" (fake cameras rendering the simulated tree) or
            "replay" (fake cameras replaying `replay_file`'s captures).
        replay_file: an MCAP recording, for cameras = "replay".
        fake_controller_host: loopback address of the fake xArm controller, or "auto" (a free 127.0.0.N).
    """
    arm: Literal["auto", "xarm", "fake-xarm", "simulated"] = "auto"
    trigger: Literal["serial", "fake"] = "fake"
    cameras: Literal["harvesters", "sim", "replay"] = "sim"
    replay_file: str = ""
    fake_controller_host: str = "auto"

    @property
    def simulated(self) -> bool:
        return self.arm != "xarm" or self.trigger != "serial" or self.cameras != "harvesters"


@dataclass
class SimConfig:
    """The simulated orchard (used when cameras = "sim").

    Fields:
        tree: benchmark tree 1-5 (the paper's five, ROI and ground truth included) or 0 for a random tree.
        seed: the random tree's seed (tree = 0).
        width, height: rendered raw image size; the rig's calibration is scaled to it.
        time_scale: simulated arm motion speed-up (1 = real time, 0 = instantaneous).
    """
    tree: int = 1
    seed: int = 0
    width: int = 720
    height: int = 540
    time_scale: float = 0.0

    def __post_init__(self) -> None:
        if not 0 <= self.tree <= 5:
            raise ValueError(f"tree: must be 1-5 (benchmark trees) or 0 (random by seed), got {self.tree}")
        if not (64 <= self.width <= 4096 and 48 <= self.height <= 4096):
            raise ValueError(f"width/height: must be 64-4096 x 48-4096, got {self.width}x{self.height}")
        if self.time_scale < 0:
            raise ValueError(f"time_scale: must be >= 0, got {self.time_scale}")


@dataclass
class SceneConfig:
    """The tree being inspected: its region of interest (map frame) and, when surveyed, its ground truth.

    Fields:
        roi_min_m, roi_max_m: corners of the ROI box in the map frame (the robot's base footprint), metres.
            Empty: taken from the simulated tree (cameras = "sim"); required on the real robot.
        ground_truth: a GT YAML file in the paper's format (`blightscout calib markers` writes one); empty: the
            simulated tree's own ground truth, or none (no F1, only coverage) on the real robot.
    """
    roi_min_m: list[float] = field(default_factory=list)
    roi_max_m: list[float] = field(default_factory=list)
    ground_truth: str = ""

    def __post_init__(self) -> None:
        for name in ("roi_min_m", "roi_max_m"):
            v = getattr(self, name)
            if v and len(v) != 3:
                raise ValueError(f"{name}: must be [x, y, z] in metres, got {v}")
        if bool(self.roi_min_m) != bool(self.roi_max_m):
            raise ValueError("roi_min_m, roi_max_m: give both or neither")
        if self.roi_min_m and not all(a < b for a, b in zip(self.roi_min_m, self.roi_max_m)):
            raise ValueError(f"roi_max_m: must be > roi_min_m on every axis, got {self.roi_min_m} -> {self.roi_max_m}")


# section name -> "module:Class" of its options dataclass (owned by that package)
SECTIONS: dict[str, str] = {
    "run": "blightscout.config:RunConfig",
    "drivers": "blightscout.config:DriversConfig",
    "sim": "blightscout.config:SimConfig",
    "scene": "blightscout.config:SceneConfig",
    "bus": "bus.session:BusConfig",
    "robot": "robot_model.config:RobotConfig",
    "workspace": "robot_model.config:ReachabilityOptions",
    "arm": "drivers.xarm_arm:XArmConfig",
    "mobile_base": "drivers.base:BaseConfig",   # not "base": that top-level key names the defaults (sim/field)
    "trigger": "drivers.trigger_board:TriggerBoardConfig",
    "cameras": "drivers.stereo_camera:StereoCameraConfig",
    "perception": "pipeline.perception.config:PerceptionConfig",
    "mapping": "pipeline.mapping.config:MapConfig",
    "planning": "pipeline.planning.config:PlanningConfig",
    "evaluation": "pipeline.evaluation.config:EvaluationConfig",
    "recorder": "recorder.config:RecorderConfig",
    "calib": "calib.config:CalibConfig",
    "ros2": "bus.ros2.node:Ros2Config",
}


def section_class(name: str) -> type | None:
    """The options dataclass of section `name`, or None if that part is not installed/built yet."""
    module, _, attr = SECTIONS[name].partition(":")
    try:
        return getattr(importlib.import_module(module), attr)
    except (ImportError, AttributeError):
        return None


class AppConfig:
    """All sections of one setup, as attributes (`cfg.run.viewpoints`, `cfg.mapping.resolution_m`)."""

    def __init__(self, sections: dict[str, Any], source: str, base: str = "sim"):
        self.sections = sections
        self.source = source
        self.base = base  # "sim" or "field": which embedded defaults were under the file
        for k, v in sections.items():
            setattr(self, k, v)

    def __repr__(self) -> str:
        return f"AppConfig(source={self.source!r}, sections={list(self.sections)})"

    def to_toml(self) -> str:
        base = 'base = "field"\n\n' if self.base == "field" else ""
        return f"# resolved configuration (from {self.source})\n" + base + to_toml(
            {k: v for k, v in self.sections.items()})


def _read_toml(path: pathlib.Path) -> dict:
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such config file") from None
    except IsADirectoryError:
        raise ConfigError(f"{path}: is a directory; --config wants a .toml file (see blightscout/configs/)") from None
    except OSError as e:
        raise ConfigError(f"{path}: cannot read the config file ({e.strerror or e})") from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path}: not valid TOML: {e}") from None


def parse_override(text: str) -> dict:
    """`section.key=value` (value in TOML syntax, bare words taken as strings) -> nested dict."""
    return set_layer(text)[1]


def set_layer(text: str) -> tuple[str, dict]:
    """(`--set section.key`, nested dict) of one `--set section.key=value`: the flag layer, named as the user
    wrote it, that errors in its value are blamed on."""
    if "=" not in text:
        raise ConfigError(f"--set {text!r}: expected section.key=value")
    dotted, raw = text.split("=", 1)
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    out: dict = {}
    cur = out
    parts = dotted.strip().split(".")
    for p in parts[:-1]:
        cur = cur.setdefault(p, {})
    cur[parts[-1]] = value
    return f"--set {dotted.strip()}", out


#: command-line overrides: one table, or (flag, table) pairs each named after the flag that gave it
Overrides = dict | list[tuple[str, dict]]


def flag_layers(overrides: Overrides | None) -> list[tuple[str, dict]]:
    """(where, table) of each command-line override, in order; a plain dict is one layer, "command line"."""
    if not overrides:
        return []
    if isinstance(overrides, dict):
        return [("command line", overrides)]
    return [(where, table) for where, table in overrides if table]


def choose_base(user: dict, where: str = "config file") -> tuple[str, str]:
    """(base name, why) for a user's config file: "field" when it says `base = "field"` or its [drivers] names
    real hardware (arm = "xarm", trigger = "serial", cameras = "harvesters"), else "sim". A field file never
    inherits simulation values. Only the file decides (a --set flag changes values, not the base)."""
    explicit = user.get("base")
    if explicit is not None:
        if explicit not in BASES:
            raise ConfigError(f"{where}: base: must be one of {', '.join(map(repr, BASES))}, got {explicit!r}")
        return explicit, f'base = "{explicit}" in the file'
    drivers = user.get("drivers") if isinstance(user.get("drivers"), dict) else {}
    real = [f"{k} = {drivers[k]!r}" for k, v in (("arm", "xarm"), ("trigger", "serial"), ("cameras", "harvesters"))
            if drivers.get(k) == v]
    if real:
        return "field", f"its [drivers] {', '.join(real)} is real hardware"
    return "sim", "no real hardware in its [drivers]" if user else "no config file"


def config_layers(path: str | pathlib.Path | None = None,
                  overrides: Overrides | None = None) -> list[tuple[str, str, dict]]:
    """The layers `load_config` merges, in order: (kind, where, table) with kind "default" (the embedded base
    file), "file" (the user's file, `base` key removed) and "flag" (one per command-line override, `where` the
    flag: `--views`, `--set run.viewpoints`, or "command line" for a plain dict). Raises ConfigError for
    unknown sections, naming the file or flag."""
    user: dict = {}
    p = None
    if path is not None:
        p = pathlib.Path(path)
        user = _read_toml(p)
        unknown = sorted(set(user) - set(SECTIONS) - {"base"})
        if unknown:
            raise ConfigError(f"{p}: unknown section{'s' if len(unknown) > 1 else ''} "
                              f"[{'], ['.join(unknown)}] (known: {', '.join(SECTIONS)}; and the key base)")
    flags = flag_layers(overrides)
    for where, table in flags:
        unknown = sorted(set(table) - set(SECTIONS))
        if unknown:
            raise ConfigError(f"{where}: unknown section{'s' if len(unknown) > 1 else ''} {', '.join(unknown)} "
                              f"(known: {', '.join(SECTIONS)})")
    base, _why = choose_base(user, str(p) if p is not None else "config file")
    layers = [("default", BASES[base].name, _read_toml(BASES[base]))]
    if p is not None:
        layers.append(("file", str(p), {k: v for k, v in user.items() if k != "base"}))
    layers += [("flag", where, table) for where, table in flags]
    return layers


def _section(name: str, table: Any, where: str) -> Any:
    """Section `name` built from its merged `table`; a ConfigError names `where` (the layer just laid on)."""
    if not isinstance(table, dict):
        raise ConfigError(f"{where}: [{name}] must be a table")
    cls = section_class(name)
    if cls is None:
        return dict(table)  # part not built yet: kept verbatim
    return from_dict(cls, table, f"{where}: [{name}]")


def load_config(path: str | pathlib.Path | None = None, overrides: Overrides | None = None) -> AppConfig:
    """Load the embedded base (simulation or field, `choose_base`), `path` over it, and `overrides` (from CLI
    flags: one dict, or (flag, table) pairs) over both.

    Every error names the layer that brought the bad value in: the base is checked alone, then the user's
    file over it (a file is a whole setup: its bad value is reported even when a flag overrides it), then the
    flags together (one flag may need another: `--set scene.roi_min_m` and `--set scene.roi_max_m`); when
    they fail, the flag blamed is the earliest one from which on that section stays wrong (`--views`,
    `--set run.viewpoints`)."""
    layers = config_layers(path, overrides)
    base = "field" if layers[0][1] == FIELD_DEFAULT.name else "sim"
    source = str(pathlib.Path(path)) if path is not None else \
        f"embedded default ({'field' if base == 'field' else 'simulation'})"
    data: dict = {}
    sections: dict[str, Any] = {}
    for kind, where, table in layers:
        if kind == "flag":
            continue
        data = merge(data, table)
        for name in SECTIONS:
            if kind == "default" or name in table:
                sections[name] = _section(name, data.get(name, {}), where)
    flags = [(where, table) for kind, where, table in layers if kind == "flag"]
    merged = data
    for _where, table in flags:
        merged = merge(merged, table)
    for name in SECTIONS:
        if any(name in table for _where, table in flags):
            try:
                sections[name] = _section(name, merged.get(name, {}), "command line")
            except ConfigError:
                blamed = _blamed_flag(name, data, flags)
                sections[name] = _section(name, merged.get(name, {}), blamed)   # raises, naming the flag
    cfg = AppConfig(sections, source, base)
    _default_sim_detector_model(cfg)
    _resolve_reporting_confidence(cfg)
    return cfg


def _blamed_flag(name: str, data: dict, flags: list[tuple[str, dict]]) -> str:
    """The flag to blame for section `name` failing with all `flags` laid over `data` (which it passes): the
    earliest flag touching it after which it fails with every later flag laid on too."""
    states, state = [], data
    for where, table in flags:
        state = merge(state, table)
        if name in table:
            states.append((where, state.get(name, {})))
    blamed = states[-1][0]
    for where, table in reversed(states[:-1]):
        try:
            _section(name, table, where)
        except ConfigError:
            blamed = where
            continue
        break
    return blamed


def _default_sim_detector_model(cfg: AppConfig) -> None:
    """With simulated cameras, detector "model" and no model configured, the shipped network trained on
    simulated renders (models.SIM_SYMPTOM_DETECTOR) runs; real cameras keep the one-line "no model file" error,
    because that network has never seen a real image."""
    perception, drivers = cfg.sections.get("perception"), cfg.sections.get("drivers")
    if (getattr(drivers, "cameras", None) == "sim" and getattr(perception, "detector", None) in ("model", "yolo")
            and not perception.yolo.model_path):
        from models import SIM_SYMPTOM_DETECTOR

        perception.yolo.model_path = str(SIM_SYMPTOM_DETECTOR)


def _resolve_reporting_confidence(cfg: AppConfig) -> None:
    """[evaluation] instance_min_confidence = "auto": the detector's own reporting confidence (stored beside its
    score calibration, pipeline/perception/score_calibration.json), 0.5 when it has none; a number is kept."""
    ev, perception = cfg.sections.get("evaluation"), cfg.sections.get("perception")
    if getattr(ev, "instance_min_confidence", None) != "auto" or perception is None or isinstance(perception, dict):
        return
    from pipeline.perception.score_calibration import detector_reporting_confidence

    cfg.sections["evaluation"] = cfg.evaluation = ev.resolved(detector_reporting_confidence(perception))


__all__ = ["AppConfig", "ConfigError", "DriversConfig", "RunConfig", "SimConfig", "load_config",
           "parse_override", "set_layer"]
