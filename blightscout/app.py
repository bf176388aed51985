"""Wiring: from a config to running nodes — the drivers node (real or fake devices), the recorder, the
pipeline's inspection loop — and the run directory's outputs.

`blightscout inspect` runs all nodes as threads of one process, each with its own Zenoh session on the
loopback bus; the pipeline only ever talks to the drivers through the bus, exactly as it would to the drivers
process of the real robot (`blightscout drivers`).
"""
from __future__ import annotations

import contextlib
import logging
import socket
import threading
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from blightscout.config import AppConfig
from blightscout.config_loader import ConfigError
from blightscout.errors import StartupError
from bus import topics
from bus import messages as m
from bus.node import Node
from bus.session import BusConfig
from pipeline.report.budget import PlotBudget, stop_deadline   # threading and time only: cheap at start-up

log = logging.getLogger(__name__)


# ---------------------------------------------------------------------------------------------- scene
@dataclass
class Scene:
    """The tree being inspected: ROI box (map frame), ground truth (or None), and the simulated tree."""
    roi_min: np.ndarray
    roi_max: np.ndarray
    ground_truth: Any | None
    sim_tree: Any | None
    description: str


def build_scene(cfg: AppConfig) -> Scene:
    from calib.ground_truth import load_ground_truth

    sc = cfg.scene
    tree = None
    if cfg.drivers.cameras == "sim":
        from mocks.sim.benchmark_trees import benchmark_tree, random_tree

        tree = benchmark_tree(cfg.sim.tree) if cfg.sim.tree > 0 else random_tree(cfg.sim.seed)
        desc = (f"SIMULATED benchmark tree {cfg.sim.tree}" if cfg.sim.tree > 0
                else f"SIMULATED random tree (seed {cfg.sim.seed})")
    else:
        desc = "real tree"
    if sc.roi_min_m:
        roi_min, roi_max = np.asarray(sc.roi_min_m, float), np.asarray(sc.roi_max_m, float)
    elif tree is not None:
        roi_min, roi_max = np.asarray(tree.roi_min, float), np.asarray(tree.roi_max, float)
    else:
        raise ConfigError("[scene] roi_min_m / roi_max_m: required on the real robot (the tree's box in the "
                          "base-footprint frame, metres)")
    gt = None
    if sc.ground_truth:
        from calib.ground_truth import GroundTruthFormatError

        try:
            gt = load_ground_truth(sc.ground_truth)
        except GroundTruthFormatError as e:
            raise ConfigError(f"[scene] ground_truth: {e}") from e
    elif tree is not None:
        gt = tree.ground_truth
    return Scene(roi_min, roi_max, gt, tree, desc)


# ---------------------------------------------------------------------------------------------- bus
def _port_free(host: str, port: int) -> bool:
    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as Zenoh binds: TIME_WAIT is not "in use"
        try:
            s.bind((host, port))
            return True
        except OSError:
            return False


# ---------------------------------------------------------------------------------------------- robot side
@dataclass
class RobotParts:
    robot_model: Any
    collision: Any
    motion: Any
    reachability: Any | None


def build_robot(cfg: AppConfig, speed_scale: float) -> RobotParts:
    """Kinematics, collision model, motion planner (limits scaled by the run's speed) and reachability map."""
    from robot_model.collision import CollisionModel
    from robot_model.kinematics import RobotModel
    from robot_model.motion import MotionPlanner

    robot_model = RobotModel(cfg.robot)
    collision = CollisionModel(robot_model)
    mo = cfg.robot.motion
    mo = replace(mo, velocity_scale=mo.velocity_scale * speed_scale, acceleration_scale=mo.acceleration_scale * speed_scale)
    motion = MotionPlanner(robot_model, collision, mo)
    reach = load_reachability(cfg, robot_model)
    return RobotParts(robot_model, collision, motion, reach)


def cache_dir() -> Path:
    """Where cached artefacts (the reachability map) live: $BLIGHTSCOUT_CACHE_DIR or ~/.cache/blightscout."""
    import os

    return Path(os.environ.get("BLIGHTSCOUT_CACHE_DIR", Path.home() / ".cache" / "blightscout"))


def load_reachability(cfg: AppConfig, robot_model: Any, progress: bool = False) -> Any | None:
    """The cached reachability map for this robot config and [workspace] options (built on first use)."""
    from robot_model.reachability import cache_path, load_or_build

    opts = cfg.workspace
    path = cache_path(cache_dir(), cfg.robot, opts)
    if not path.exists():
        print(f"building the reachability map ({opts.n_samples:,} samples, once; cached at {path}) ...", flush=True)
    return load_or_build(cache_dir(), cfg.robot, opts, progress=_ProgressLines("reachability map"))


class _ProgressLines:
    """progress(done, total) as a line every 15 s (`  reachability map: 40 % after 25 s`): a long one-time
    build before the progress display starts never looks frozen, on a terminal or in a log."""

    def __init__(self, what: str, every_s: float = 15.0):
        self.what, self.every_s = what, every_s
        self.t0 = self.last = time.monotonic()

    def __call__(self, done: int, total: int) -> None:
        now = time.monotonic()
        if now - self.last >= self.every_s and done < total:
            self.last = now
            print(f"  {self.what}: {100 * done / max(total, 1):.0f} % after {now - self.t0:.0f} s", flush=True)


# ---------------------------------------------------------------------------------------------- drivers
def resolve_arm_kind(cfg: AppConfig) -> str:
    """"auto" means the real SDK against the fake controller where port 502 can be bound (root), else the
    pure simulated arm."""
    kind = cfg.drivers.arm
    if kind == "auto":
        host = cfg.drivers.fake_controller_host
        kind = "fake-xarm" if _port_free("127.0.0.1" if host == "auto" else host, 502) else "simulated"
    return kind


def start_fake_controller(cfg: AppConfig, stack: contextlib.ExitStack) -> Any:
    from mocks.fake_xarm_controller import FakeXArmController

    host = cfg.drivers.fake_controller_host
    if host == "auto":
        ctrl = FakeXArmController.on_free_loopback()
        stack.callback(ctrl.stop)
        return ctrl
    return stack.enter_context(FakeXArmController(host=host))


def build_drivers_node(cfg: AppConfig, bus: BusConfig, scene: Scene, robot_model: Any,
                       stack: contextlib.ExitStack, role: str = "hub", camera_fk: Any = None) -> Any:
    """The drivers node with the configured devices, real or fake (fakes are started on `stack`).
    camera_fk: for simulated cameras, q -> T_scene_leftoptical (default robot_model.fk_camera: the scene is in
    the base-footprint frame); the row's renderer passes the base's pose in the row frame times it."""
    from drivers.node import DriversNode

    d = cfg.drivers
    arm_kind = resolve_arm_kind(cfg)
    fake_controller = None
    if arm_kind in ("xarm", "fake-xarm"):
        from drivers.xarm_arm import XArmDriver

        arm_cfg, clock = cfg.arm, None
        if arm_kind == "fake-xarm":
            from drivers.run_clock import RunClock

            fake_controller = start_fake_controller(cfg, stack)
            arm_cfg = replace(arm_cfg, ip=fake_controller.host)
            clock = RunClock()   # SIMULATED controller on this busy machine: the watchdog counts this process's run time
        arm = XArmDriver(arm_cfg, workspace_check=_fk_workspace_check(cfg, robot_model), clock=clock)
    else:
        from mocks.sim_arm import SimArmConfig, SimulatedArm

        arm = SimulatedArm(SimArmConfig(time_scale=cfg.sim.time_scale, initial_q_rad=tuple(_home())),
                           workspace_check=_fk_workspace_check(cfg, robot_model))

    if d.trigger == "fake":
        from mocks.fake_trigger_board import FakeTriggerBoard

        fake_board = stack.enter_context(FakeTriggerBoard())
        from drivers.trigger_board import SerialTriggerBoard

        board = SerialTriggerBoard(replace(cfg.trigger, port=fake_board.port))
    else:
        fake_board = None
        from drivers.trigger_board import SerialTriggerBoard

        board = SerialTriggerBoard(cfg.trigger)

    if d.cameras in ("sim", "replay"):
        if fake_board is None:
            raise ConfigError("[drivers] cameras = sim/replay: fake cameras need the fake trigger board "
                              "(trigger = \"fake\")")
        from mocks.fake_cameras import FakeStereoCamera

        if d.cameras == "sim":
            from calib.stereo_model import load_rig_stereo_model
            from mocks.sim.camera_source import SimCameraSource
            from mocks.sim.renderer import StereoRenderer

            renderer = stack.enter_context(StereoRenderer(scene.sim_tree, load_rig_stereo_model(),
                                                          cfg.sim.width, cfg.sim.height))
            renderer.warm_up()  # compile the shading kernels before the first capture's timeout runs
            source = SimCameraSource(renderer, camera_fk or robot_model)
        else:
            from mocks.replay_source import ReplayImageSource

            source = ReplayImageSource(d.replay_file)
        camera = FakeStereoCamera(fake_board, source)
    else:
        from drivers.stereo_camera import HarvestersStereoCamera

        camera = HarvestersStereoCamera(cfg.cameras)
    from robot_model.collision import CollisionModel
    from robot_model.motion import MotionPlanner

    # joint-target goals (arm/goal without a trajectory) are planned around the robot itself and its base
    joint_planner = MotionPlanner(robot_model, CollisionModel(robot_model), cfg.robot.motion)
    from blightscout.mobile_base import build_base

    base = build_base(cfg, stack)   # None for [mobile_base] kind = "none" (the paper's fixed base)
    node = DriversNode(bus, arm, board, camera, stereo_model=stereo_model_for(cfg), role=role,
                       description=f"arm={arm_kind} trigger={d.trigger} cameras={d.cameras}"
                                   + (f" base={cfg.mobile_base.kind}" if base is not None else ""),
                       plan_fn=joint_planner.plan, robot_model=robot_model, base=base,
                       base_config=cfg.mobile_base)
    node.fake_controller = fake_controller  # SIMULATED controller behind the real SDK (tests inject faults)
    node.fake_board = fake_board
    return node


def _home() -> np.ndarray:
    """The paper's start pose [0, -45, -45, 0, 0, 90] deg (the fake controller powers up there too)."""
    from robot_model.xarm6 import HOME_Q

    return np.asarray(HOME_Q, dtype=float)


def _fk_workspace_check(cfg: AppConfig, robot_model: Any):
    """q -> True when the flange and the camera stay inside the configured workspace box (else ValueError)."""
    def check(q) -> bool:
        q = np.asarray(q, dtype=float)
        for name, T in (("flange", robot_model.fk_flange(q)), ("camera", robot_model.fk_camera(q))):
            p = T[:3, 3]
            if not cfg.robot.in_workspace(p):
                raise ValueError(f"{name} at {np.round(p, 3).tolist()} m is outside the workspace box "
                                 f"{list(cfg.robot.workspace_min_m)} -> {list(cfg.robot.workspace_max_m)}")
        return True
    return check


def stereo_model_for(cfg: AppConfig) -> Any:
    """The stereo model the cameras produce: the rig's calibration, scaled to the simulated resolution."""
    from calib.camera_info import RIG_LEFT, RIG_RIGHT, load_camera_info
    from calib.stereo_model import StereoModel

    if cfg.drivers.cameras == "sim":
        from mocks.sim.renderer import scaled_camera_info

        return StereoModel(scaled_camera_info(load_camera_info(RIG_LEFT), cfg.sim.width, cfg.sim.height),
                           scaled_camera_info(load_camera_info(RIG_RIGHT), cfg.sim.width, cfg.sim.height))
    cam = cfg.cameras
    left = getattr(cam, "left_calibration", "") or RIG_LEFT
    right = getattr(cam, "right_calibration", "") or RIG_RIGHT
    return StereoModel(load_camera_info(left), load_camera_info(right))


# ---------------------------------------------------------------------------------------------- the run
@dataclass
class RunResult:
    state: str
    reason: str
    run_dir: Path
    views: int
    coverage: float
    mean_f1: float | None
    symptoms: int
    faults: list[str]


#: how an inspection loop ends by itself (not a fault or a stop it can be resumed from): from then on run.json
#: says so ("loop_ended") until the outputs are written, and a resume takes no further view (run_inspection)
LOOP_ENDED = ("completed", "stopped")


@dataclass
class OutputsBehind:
    """A run whose inspection loop has ended by itself while its outputs are still to be written
    (run_inspection outputs_behind): how the loop ended (state, reason, the views committed) and `write()`,
    which writes the outputs (map, symptoms, plots, report.html, how the segment ended into run.json), releases
    the run directory and returns the run's RunResult. Call it once, on any thread: the directory stays locked
    until then (a process killed before it leaves a run whose resume writes them)."""

    state: str
    reason: str
    run_dir: Path
    views: int
    finish: Any           # () -> RunResult: _finish with everything the loop left
    owner: Any            # blightscout.rundir.RunOwner, released by write()

    def write(self) -> RunResult:
        try:
            result = self.finish()
        except BaseException as e:
            self.owner.release(e)
            raise
        self.owner.release()
        return result


def seeded(cfg: AppConfig) -> tuple[Any, Any]:
    """The perception and planning configs with [run] seed added to their own seeds (oracle noise, k-means),
    so runs of an experiment differ by their run seed alone (seed 0 leaves the sections' seeds unchanged)."""
    perc, plan = cfg.perception, cfg.planning
    if cfg.run.seed:
        perc = replace(perc, oracle=replace(perc.oracle, seed=perc.oracle.seed + cfg.run.seed))
        plan = replace(plan, candidates=replace(plan.candidates, seed=plan.candidates.seed + cfg.run.seed))
    return perc, plan


def ask_operator_to_resume(result: m.ArmGoalResult) -> bool:
    """On a terminal: ask whether to clear the fault and go on (the arm holds meanwhile)."""
    import sys

    if not sys.stdin or not sys.stdin.isatty():
        return False
    name = result.fault.name if result.HasField("fault") else "fault"
    answer = input(f"\narm fault {name}: {result.message}\nThe arm holds. Check it, then type 'r' to clear the "
                   "fault and resume here, or Enter to stop the run (it can be resumed later): ")
    return answer.strip().lower() in ("r", "resume", "y", "yes")


def run_inspection(cfg: AppConfig, run_dir: Path, resume_from: Path | None = None, progress: bool = True,
                   stop_event: threading.Event | None = None,
                   on_fault: Any = ask_operator_to_resume, on_drivers: Any = None,
                   scene: Scene | None = None, on_view: Any = None,
                   outputs_behind: bool = False) -> RunResult | OutputsBehind:
    """Run the whole inspection described by `cfg` into `run_dir` and write every output.

    resume_from: the same directory as run_dir, to continue a stopped run from its last complete viewpoint
    (blightscout/run_journal.py); None starts a new run in run_dir.
    `stop_event` (a blightscout.stop.StopRequest set by SIGINT/SIGTERM, or any threading.Event), or Ctrl-C
    under Python's own handler (KeyboardInterrupt in this thread), stops the arm first (arm/stop), then ends
    the loop wherever it waits (a capture, a motion, the settling); the recording, map and reports are still
    written, run.json says what stopped the run, and the run can be resumed. A StopRequest's signal during the
    start-up (the kernels' compilation, the reachability build, the drivers' start) ends it at once. `on_fault(result)`
    decides whether to clear an arm fault and go on (default: ask on a terminal, else stop resumably);
    `on_drivers(drivers_node)` is called once the devices are up (tests inject faults through it).
    scene: the tree to inspect, instead of the one [sim]/[scene] describe (the row gives each tree's box and
    ground truth in the footprint frame of its stop).
    `on_view(rec)` is called with each committed viewpoint's inspection.ViewRecord, also with progress off (the
    row prints a compact line per view through it).
    outputs_behind: when the loop ends by itself (LOOP_ENDED: the arm is free, a row stows and drives on), return
    at once an OutputsBehind, whose write() the caller runs (on any thread) to write the outputs; after a fault,
    a stop or a failure they are written before returning, as without it. A stop (`stop_event`) while they are
    written behind limits their plots as after a stop in the loop, and keeps "loop_ended" for a resume to draw them.
    Once the loop has ended by itself, run.json says so ("loop_ended": its state, reason and stopped_by) until the
    outputs are written: a resume of a run killed (or failed) while writing them takes no further view and
    starts no drivers (the robot may stand elsewhere by now) and writes the outputs of the committed views.
    Whatever happens, run.json says how this segment ended (blightscout/rundir.py)."""
    from blightscout.run_journal import Restored, RunJournal
    from blightscout.rundir import RunOwner, read_status

    run_dir = Path(run_dir)
    resuming = resume_from is not None
    if resuming:
        if Path(resume_from).resolve() != run_dir.resolve():
            raise ValueError(f"resume_from {resume_from} must be run_dir {run_dir}: a run resumes in its directory")
        read_status(run_dir)                   # RunDirError when it is not a run directory
    owner = RunOwner(run_dir).lock()           # before anything touches files another process may be writing
    try:
        # its loop had ended by itself: only the outputs are left to write (read with the lock held)
        ended = read_status(run_dir).get("loop_ended") if resuming else None
        journal = RunJournal(run_dir)
        if resuming:
            restored = journal.restore()
            earlier_faults = list(read_status(run_dir).get("faults") or [])
        else:
            journal.reset()
            restored, earlier_faults = Restored(-1, None, [], [], 0.0), []
        rec_name = "recording.mcap" if not resuming else _free_name(run_dir, "recording-resume-{}.mcap")
        owner.begin(fresh=not resuming, first_viewpoint=restored.viewpoint + 1, planner=cfg.run.planner,
                    viewpoints=cfg.run.viewpoints, recording=rec_name if cfg.run.record and not ended else None,
                    resumed_from=str(run_dir) if resuming else None)
        if resuming:  # a killed segment's recording has no footer: make it readable again
            for line in owner.salvage_recordings():
                if progress:
                    print(f"resume: {line}", flush=True)
        tmp = run_dir / ".config.toml.tmp"     # a resume reads it back: never half a file, even on Ctrl-C
        tmp.write_text(cfg.to_toml())
        tmp.replace(run_dir / "config.toml")
        if ended:
            if progress:
                print(f"resume: the run's views were done ({ended.get('reason', '')}); writing its outputs",
                      flush=True)
            outcome, finish = _ended_segment(cfg, run_dir, journal, restored, ended, scene)
        else:
            outcome, finish = _run_segment(cfg, run_dir, owner, journal, restored, earlier_faults, rec_name,
                                           progress, stop_event, on_fault, on_drivers, scene, on_view)
        if outputs_behind and outcome is not None and outcome.state in LOOP_ENDED:
            # every plot, unless a stop comes while they are drawn: then as after a stop in the loop (_plot_budget);
            # the run then keeps run.json "loop_ended" (_finish), so a resume draws the ones left out
            plots = None if stop_event is None else PlotBudget(stop=stop_event,
                                                               stop_budget_s=cfg.run.interrupt_outputs_budget_s)
            return OutputsBehind(outcome.state, outcome.reason, run_dir, len(outcome.views),
                                 lambda: finish(owner, earlier_faults, plots), owner)
        result = finish(owner, earlier_faults)
    except BaseException as e:
        owner.release(e)
        raise
    owner.release()
    return result


def check_detector(cfg: AppConfig, detector: Any) -> None:
    """Refuse, before anything moves, a SIMULATED detector (the oracle) with real cameras: it needs the
    renderer's instance ids, so it would fail on the first real capture. ConfigError naming the key."""
    if getattr(detector, "simulated", False) and cfg.drivers.cameras == "harvesters":
        from blightscout.config_loader import ConfigError

        raise ConfigError(f"{cfg.source}: perception.detector = {cfg.perception.detector!r} is the SIMULATED "
                          "oracle, which only runs on simulated captures; real cameras need a network "
                          "(perception.detector = \"model\" and perception.yolo.model_path, or inspect --model "
                          "FILE.onnx) or \"none\"")


def _free_name(run_dir: Path, pattern: str) -> str:
    n = 1
    while (run_dir / pattern.format(n)).exists():
        n += 1
    return pattern.format(n)


def _run_segment(cfg: AppConfig, run_dir: Path, owner: Any, journal: Any, restored: Any, earlier_faults: list[str],
                 rec_name: str, progress: bool, stop_event: threading.Event | None, on_fault: Any,
                 on_drivers: Any, scene: Scene | None = None, on_view_done: Any = None) -> tuple[Any, Any]:
    """One process's part of a run: from the journal's last committed viewpoint to the end of the budget or a
    stop. Returns (the loop's LoopOutcome, finish(owner, earlier_faults) -> RunResult, which writes every output
    of the whole run); after an error the outputs are written here and the error raised (see run_inspection)."""
    from pipeline.evaluation.matching import EvaluationOptions
    from pipeline.evaluation.metrics_csv import MetricsCsvWriter
    from pipeline.inspection import InspectionLoop, LoopOutcome, LoopParts, MotionFeasibility, \
        options_from_run
    from pipeline.mapping.grid import SemanticOccupancyGrid
    from pipeline.perception.perception import Perception
    from pipeline.planning.feasibility import RobotFeasibility
    from pipeline.planning.factory import make_planner

    bus = cfg.bus
    attached_model = None
    if cfg.run.drivers == "attach":
        from blightscout.attach import probe_drivers

        # no hub / no drivers: one line, before anything slow; their cameras' size and calibration, not ours
        attached_model = probe_drivers(bus, cfg.run.attach_timeout_s)
    from blightscout.stop import interruptible

    with interruptible(stop_event):          # a stop signal ends the start-up where it is (blightscout/stop.py)
        scene = scene if scene is not None else build_scene(cfg)
        owner.update(scene=scene.description)
        eval_opts = cfg.evaluation if isinstance(cfg.evaluation, EvaluationOptions) else EvaluationOptions()
        stereo_model = attached_model or stereo_model_for(cfg)
        perc_cfg, plan_cfg = seeded(cfg)
        perception = Perception(perc_cfg, stereo_model)      # a model's contract is checked here, before any motion
        check_detector(cfg, perception.detector)
        from pipeline.perception.perception import detector_description

        owner.update(detector=detector_description(perception.detector))
        robot = build_robot(cfg, cfg.run.speed_scale)
        start_k = restored.viewpoint + 1
        grid = restored.grid if restored.grid is not None else SemanticOccupancyGrid(scene.roi_min, scene.roi_max,
                                                                                     cfg.mapping)
        if not (np.allclose(grid.roi_min, scene.roi_min, atol=1e-6) and np.allclose(grid.roi_max, scene.roi_max,
                                                                                       atol=1e-6)):
            box = [np.round(b, 3).tolist() for b in (grid.roi_min, grid.roi_max, scene.roi_min, scene.roi_max)]
            raise ConfigError(f"--resume {run_dir}: its map covers the box {box[0]} -> {box[1]} m, the config's scene "
                              f"{box[2]} -> {box[3]} m; resume with the run's own config.toml")
        feas = MotionFeasibility(RobotFeasibility(robot.robot_model, robot.collision, robot.reachability), robot.motion)
        planner = make_planner(cfg.run.planner, plan_cfg, feas)
        from pipeline.mapping.instances import InstanceMap

        instances = InstanceMap(cfg.mapping.instances) if restored.instances is None else \
            InstanceMap.from_dict(restored.instances, cfg.mapping.instances)
        parts = LoopParts(perception=perception, grid=grid, planner=planner, robot_model=robot.robot_model,
                          collision=robot.collision, motion=robot.motion, ground_truth=scene.ground_truth,
                          evaluation=eval_opts, instances=instances)
    from blightscout.terminal import OperatorTerminal

    term = OperatorTerminal(cfg.run.viewpoints, quiet=not progress).__enter__()
    stack = contextlib.ExitStack()
    nodes: list[tuple[Any, threading.Thread]] = []
    outcome = None
    loop = None
    pipeline_node = None
    error: BaseException | None = None
    try:
        with interruptible(stop_event):     # until the loop runs: then its waits poll the stop
            if cfg.run.drivers == "attach":
                from blightscout.attach import wait_for_drivers

                pipeline_node = Node("pipeline", bus, role="member").open()   # no hub: one line at once
                wait_for_drivers(pipeline_node, cfg.run.attach_timeout_s)
                if progress:
                    print(f"bus: {bus.hub} (robot {bus.robot!r}): attached to the drivers running there", flush=True)
                _warm_kernels(cfg, term, robot, None)   # the drivers (and their camera) run elsewhere
            else:
                # the run's own hub: the configured one when free (viewers find it), else a private port; never
                # another run's bus (bus.rendezvous)
                drivers = build_drivers_node(cfg, bus, scene, robot.robot_model, stack, role="run")
                nodes.append((drivers, _run_reporting_error(drivers)))
                _warm_kernels(cfg, term, robot, scene)   # while the drivers start
                if not drivers.ready.wait(60) or drivers.error:
                    raise StartupError(f"the drivers node did not start: {drivers.error or 'no answer within 60 s'}")
                bus = drivers.bus
                if progress:
                    print(f"bus: {bus.hub} (robot {bus.robot!r}); watch live with: blightscout view "
                          f"--set bus.hub={bus.hub}", flush=True)
                if on_drivers is not None:
                    on_drivers(drivers)
            if cfg.run.record:
                from recorder.recorder_node import RecorderNode

                from blightscout.commands.recording import recording_attachments

                att = recording_attachments(cfg)
                att["config.toml"] = ("application/toml", cfg.to_toml().encode())
                recorder = RecorderNode(run_dir / rec_name, bus, cfg.recorder, attachments=att)
                nodes.append((recorder, recorder.run_in_thread()))
                recorder.ready.wait(10)
            if cfg.ros2.enabled:
                from blightscout import ros2_face

                nodes.append(ros2_face.start(cfg, bus, ros2_face.urdf_text(cfg), announce=progress))
            if pipeline_node is None:
                pipeline_node = Node("pipeline", bus).open()
            # every arm fault, as it happens (also from a drivers process elsewhere), is an operator event
            pipeline_node.subscribe(topics.ARM_FAULT, lambda f: term.event(
                logging.ERROR, f"arm {f.name or 'fault'} (code {f.code}): {f.message}"))
            metrics = MetricsCsvWriter(run_dir / "metrics.csv", append=start_k > 0, simulated=cfg.drivers.simulated)

            def on_view(rec, lp) -> None:
                journal.commit(rec, lp.symptom_views.observations, grid, lp.elapsed_s(), lp.symptom_views.views,
                               lp.parts.instances)
                owner.update(next_viewpoint=rec.viewpoint + 1)
                term.view_done(rec)
                if on_view_done is not None:
                    on_view_done(rec)
                if stop_event is not None and stop_event.is_set():
                    lp.request_stop()

            loop = InspectionLoop(pipeline_node, parts, options_from_run(cfg.run, _home(), cfg.drivers.simulated), run_dir,
                                  feasibility=feas, on_view=on_view, start_viewpoint=start_k, on_fault=on_fault)
            loop.restore(restored.views, restored.observations, restored.elapsed_s, restored.view_images)
        outcome, error = _drive_loop(loop, pipeline_node, metrics, run_dir, stop_event)
    except Exception as e:  # noqa: BLE001 - recorded in run.json below, then raised to the caller
        error = e
    finally:
        term.__exit__(None, None, None)
        if pipeline_node is not None:
            pipeline_node.close()
        for node, thread in reversed(nodes):
            node.stop()
            thread.join(30)
        stack.close()
    if error is not None and loop is None:
        raise error                  # nothing ran: run.json records the failure (run_inspection)
    if error is not None:
        from blightscout.errors import error_line

        outcome = LoopOutcome("failed", error_line(error)[0], loop.views, None, stopped_by="failed")
    planned = []
    if cfg.run.dry_run and loop is not None:
        from blightscout.terminal import planned_views, planned_views_table, write_planned_views

        planned = planned_views(loop.views, cfg.drivers.simulated)
        write_planned_views(planned, run_dir / "planned_views.csv")
        if progress:
            print("planned views (dry run, nothing moved; also in planned_views.csv):")
            print(planned_views_table(planned))
    budget = _plot_budget(cfg, outcome, stop_event)

    def finish(owner: Any, earlier_faults: list[str], plots: Any | None = None) -> RunResult:
        return _finish(run_dir, cfg, scene, grid, loop, outcome, eval_opts, journal, owner, earlier_faults, planned,
                       term.events, budget if plots is None else plots)

    if error is not None:
        finish(owner, earlier_faults)
        raise error
    if outcome is not None and outcome.state in LOOP_ENDED:
        owner.update(loop_ended={"state": outcome.state, "reason": outcome.reason, "stopped_by": outcome.stopped_by})
    return outcome, finish


def _ended_segment(cfg: AppConfig, run_dir: Path, journal: Any, restored: Any, ended: dict,
                   scene: Scene | None) -> tuple[Any, Any]:
    """The segment of a resumed run whose loop had ended by itself (run.json "loop_ended") but whose outputs were
    not all written (the process was killed or failed while writing them): no drivers, no further view; the
    committed views as the loop left them and its own outcome. Returns (outcome, finish) as _run_segment does."""
    from types import SimpleNamespace

    from pipeline.evaluation.matching import EvaluationOptions
    from pipeline.inspection import LoopOutcome
    from pipeline.mapping.grid import SemanticOccupancyGrid
    from pipeline.mapping.instances import InstanceMap
    from pipeline.report.symptom_views import SymptomViews

    scene = scene if scene is not None else build_scene(cfg)
    grid = restored.grid if restored.grid is not None else SemanticOccupancyGrid(scene.roi_min, scene.roi_max,
                                                                                 cfg.mapping)
    instances = InstanceMap(cfg.mapping.instances) if restored.instances is None else \
        InstanceMap.from_dict(restored.instances, cfg.mapping.instances)
    symptom_views = SymptomViews()
    symptom_views.observations, symptom_views.views = list(restored.observations), list(restored.view_images)
    # what _finish reads of a loop: the one that ran in the earlier segment, as its journal kept it
    loop = SimpleNamespace(views=list(restored.views), symptom_views=symptom_views, abandoned=False, faults=[],
                           parts=SimpleNamespace(instances=instances))
    outcome = LoopOutcome(ended["state"], ended.get("reason", ""), loop.views, None,
                          stopped_by=ended.get("stopped_by", ""))
    eval_opts = cfg.evaluation if isinstance(cfg.evaluation, EvaluationOptions) else EvaluationOptions()

    def finish(owner: Any, earlier_faults: list[str], plots: Any | None = None) -> RunResult:
        return _finish(run_dir, cfg, scene, grid, loop, outcome, eval_opts, journal, owner, earlier_faults,
                       budget=plots)

    return outcome, finish


#: After a stop, how long the loop may take to end by itself (every wait it makes polls the stop, so it ends at
#: once unless a computation is under way: perception, a planner's step); then it is left to end on its own
#: and the outputs are written from the last committed viewpoint, so the process is gone within seconds.
LOOP_STOP_JOIN_S = 3.0


def _drive_loop(loop: Any, pipeline_node: Node, metrics: Any, run_dir: Path,
                stop_event: threading.Event | None) -> tuple[Any, BaseException | None]:
    """Run the loop on a worker thread while this (main) thread watches for a stop: `stop_event` set (a
    StopRequest's SIGINT/SIGTERM, or a caller's event) or KeyboardInterrupt (Python's own Ctrl-C handler).
    On a stop: the loop is told (its waits wake on it), arm/stop is sent at once, and the loop is given
    LOOP_STOP_JOIN_S to end. Returns (outcome, error): an interruption is the outcome "interrupted" with the true
    reason, whatever the loop was doing (a capture or motion cut short is part of it, not an error)."""
    from pipeline.inspection import InspectionError, LoopOutcome

    box: dict[str, Any] = {}

    def work() -> None:
        try:
            box["outcome"] = loop.run(metrics, run_dir / "timing.csv")
        except BaseException as e:  # noqa: BLE001 - reported by the caller
            box["error"] = e

    worker = threading.Thread(target=work, name="inspection-loop", daemon=True)
    worker.start()
    threading.Thread(target=_preload_plotting, name="preload-plotting", daemon=True).start()
    reason = None
    try:
        while worker.is_alive():
            if stop_event is not None and stop_event.wait(0.1):
                reason = getattr(stop_event, "reason", "stopped on request")
                break
            worker.join(0.1)
    except KeyboardInterrupt:
        reason = "stopped by the operator (Ctrl-C)"
    if reason is None and stop_event is not None and stop_event.is_set():
        # set while this thread was in join(): the loop saw it first (on_view) and ended by itself
        reason = getattr(stop_event, "reason", "stopped on request")
    if reason is not None:
        loop.request_stop()      # first (a flag): the motion the arm/stop cuts short is then no fault
        stop_note = _stop_arm(pipeline_node)         # motion stops first
        worker.join(LOOP_STOP_JOIN_S)
        if worker.is_alive():
            loop.abandon()   # it commits no further viewpoint; the outputs come from the committed ones
            log.warning("the inspection loop was still computing %.0f s after the stop; the run ends without it",
                        LOOP_STOP_JOIN_S)
    metrics.close()
    outcome, error = box.get("outcome"), box.get("error")
    # a loop that reached its own end (budget, stop rule, fault) before it saw the stop keeps that outcome
    if reason is not None and (outcome is None or outcome.state == "interrupted"):
        if isinstance(error, InspectionError):
            error = None     # the stop cut a capture, a motion or a plan short: that is the interruption
        outcome = LoopOutcome("interrupted", reason + (f"; {stop_note}" if stop_note else ""), loop.views,
                              outcome.last_evaluation if outcome else None, stopped_by="interrupted")
    return outcome, error


def _preload_plotting() -> None:
    """Import matplotlib (Agg) and the report's modules while the loop runs (a daemon thread; the main
    thread stays free for the signals): the finishing outputs after a stop then spend their seconds drawing,
    not importing (about 2 s of the exit at load 30 on the 2-core VM)."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot  # noqa: F401 - imported for the finishing outputs

        import pipeline.report.outputs  # noqa: F401
    except Exception:  # noqa: BLE001 - the outputs import it again and report a real failure there
        log.debug("preloading matplotlib failed", exc_info=True)


def kernel_groups(cfg: AppConfig, robot: RobotParts, scene: Scene | None) -> list:
    """The run's numba kernels as pipeline.warmup.KernelGroups: the map, the robot and (with a simulated tree
    here) the simulated camera. cpu_s: CPU seconds from an empty cache on the reference 2-core VM, measured
    by `python -m benchmarks first_run`."""
    from pipeline.warmup import KernelGroup, warm_map_kernels, warm_robot_kernels

    def camera() -> None:
        from calib.stereo_model import load_rig_stereo_model
        from mocks.sim.renderer import StereoRenderer

        with StereoRenderer(scene.sim_tree, load_rig_stereo_model(), 16, 12) as r:   # SIMULATED camera
            r.render(np.asarray(robot.robot_model.fk_camera(_home())))

    groups = [KernelGroup("map", "the map's kernels (cloud lifting, integration, queries, ray casting)", 26.0,
                          lambda: warm_map_kernels(cfg.mapping, cfg.planning.gain, cfg.perception.cloud)),
              KernelGroup("robot", "the robot's kernels (kinematics, IK, collision checks)", 16.0,
                          lambda: warm_robot_kernels(robot.robot_model, robot.collision, robot.motion,
                                                     robot.reachability))]
    if scene is not None and scene.sim_tree is not None:
        groups.append(KernelGroup("camera", "the simulated camera's renderer", 4.0, camera))
    return groups


def _warm_kernels(cfg: AppConfig, term: Any, robot: RobotParts, scene: Scene | None) -> None:
    """Compile (or load from numba's disk cache, robot_model/kernel_cache.py) the run's kernels before the
    first viewpoint, one announced line per group that really compiles (pipeline/warmup.py), so their
    one-time cost is in no view's timings (and the first capture does not outlast its timeout while the
    renderer compiles)."""
    from pipeline.warmup import warm_groups

    t0 = time.perf_counter()
    count, _ = warm_groups(kernel_groups(cfg, robot, scene), term.note, term.status)
    if count:
        term.note(f"kernels compiled in {time.perf_counter() - t0:.0f} s (cached for later runs: "
                  f"{_kernel_cache_dir()})")


def _kernel_cache_dir() -> str:
    from robot_model.kernel_cache import cache_dir

    return str(cache_dir())


def _run_reporting_error(node: Any) -> threading.Thread:
    """Run a node on a daemon thread whose failure is reported by the caller from `node.error` (one line at
    the CLI), not as a second traceback from the thread."""
    def target() -> None:
        try:
            node.run()
        except Exception:  # noqa: BLE001 - node.error holds it; the traceback goes to the debug log
            log.debug("node %s failed", node.name, exc_info=True)

    t = threading.Thread(target=target, name=f"node:{node.name}", daemon=True)
    t.start()
    return t


def _stop_arm(node: Node) -> str:
    """arm/stop now; "" when the drivers confirmed it, else what is known (for the run's reason line)."""
    try:
        r = node.request(topics.ARM_STOP, m.ArmGoal(goal_id="operator-stop"), timeout_s=2.0)
    except Exception as e:  # noqa: BLE001 - BusTimeout or RemoteError; best effort: the drivers also stop on shutdown
        log.warning("arm/stop got no answer: %s", e)
        return "arm/stop got no answer: the arm's state is unknown (check it)"
    if not r.ok or r.stop_unconfirmed:
        log.warning("arm/stop: %s", r.message)
        return f"arm/stop: {r.message}"
    return ""


def _write_instances(out: Path, grid: Any, instances: Any, ground_truth: Any | None, eval_opts: Any,
                     simulated: bool, budget: Any | None = None) -> dict:
    """The map's symptom instances beside its clusters: instances.csv, instances_pr.csv, plots/instances_pr.png
    and instances_eval.json (pipeline/evaluation/instances.py); returns what instances_eval.json holds."""
    from pipeline.evaluation.instances import write_instance_outputs
    from pipeline.evaluation.matching import predicted_symptoms
    from pipeline.perception.detection import DEFAULT_CLASS_NAMES

    roi = (grid.roi_min, grid.roi_max) if eval_opts.require_gt_in_roi else None
    return write_instance_outputs(out, instances, ground_truth, eval_opts, DEFAULT_CLASS_NAMES, simulated,
                                  predicted_symptoms(grid, eval_opts), roi, budget)


def _plot_budget(cfg: AppConfig, outcome: Any, stop_event: threading.Event | None) -> Any:
    """The finishing plots' budget (pipeline/report/budget.py): every plot for a run that ended by itself;
    after a stop, plots are started only until [run] interrupt_outputs_budget_s after the signal (from now
    when the time of the signal is not known), and none after a second signal (StopRequest.again)."""
    if outcome is None or outcome.state != "interrupted":
        return PlotBudget()
    return PlotBudget(stop_deadline(stop_event, cfg.run.interrupt_outputs_budget_s), getattr(stop_event, "again", None))


def _finish(run_dir: Path, cfg: AppConfig, scene: Scene, grid: Any, loop: Any, outcome: Any, eval_opts: Any,
            journal: Any, owner: Any, earlier_faults: list[str], planned_views: list | None = None,
            events: list[str] | None = None, budget: Any | None = None) -> RunResult:
    """Cut the run back to its last committed viewpoint (a view cut short by a stop is not half kept), then
    write the map, symptoms, plots and report of the whole run, and how this segment ended into run.json.
    The plots are drawn through `budget` (default all; _plot_budget): those it skipped are listed in run.json
    ("plots_skipped"), and an earlier segment's file of the same name is removed (it shows an older map)."""
    from blightscout.rundir import read_status, staged_outputs
    from pipeline.mapping import octomap_io
    from pipeline.mapping.grid import SemanticOccupancyGrid
    from pipeline.report.outputs import RunInfo, write_run_outputs

    from pipeline.mapping.instances import InstanceMap

    budget = budget or PlotBudget()
    committed = journal.rollback()
    instances = loop.parts.instances if loop is not None else None
    if (loop is not None and loop.abandoned) or grid.frames_integrated != journal.committed_frames:
        grid = journal.committed_grid() or SemanticOccupancyGrid(scene.roi_min, scene.roi_max, cfg.mapping)
        kept = journal.committed_instances()
        instances = InstanceMap(cfg.mapping.instances) if kept is None else \
            InstanceMap.from_dict(kept, cfg.mapping.instances)
    views = [v for v in (loop.views if loop is not None else []) if v.viewpoint <= committed]
    observations = None
    if loop is not None:
        loop.symptom_views.observations = [o for o in loop.symptom_views.observations if o.viewpoint <= committed]
        loop.symptom_views.views = [v for v in loop.symptom_views.views if v.viewpoint <= committed]
        observations = loop.symptom_views
    state = outcome.state if outcome is not None else "failed"
    reason = outcome.reason if outcome is not None else "the run failed before the loop ended"
    last = views[-1] if views else None
    f1 = last.mean_f1 if last else None
    status = read_status(run_dir)
    segments = status.get("segments") or []
    resumed = None
    if len(segments) > 1:
        prev = segments[-2]
        resumed = f"{prev.get('how', 'stopped')}: {prev.get('reason', '')}".rstrip(": ")
    info = RunInfo(title=f"blightscout inspection: {run_dir.name}", simulated=cfg.drivers.simulated, state=state,
                   reason=reason, scene=scene.description, planner=cfg.run.planner,
                   viewpoint_budget=cfg.run.viewpoints, dry_run=cfg.run.dry_run, resumed_from=resumed,
                   first_viewpoint=int(segments[-1].get("first_viewpoint", 0)) if segments else 0,
                   known_trunk_xy=None if scene.sim_tree is None else scene.sim_tree.trunk_xy,
                   planned_views=planned_views or [], events=events or [], recorded=cfg.run.record,
                   detector=status.get("detector") or "")
    with staged_outputs(run_dir) as out:      # each output appears complete, or not at all
        grid.save_npz(out / "map.npz")
        octomap_io.write_bt(grid, out / "map.bt")
        octomap_io.write_ot(grid, out / "map.ot")
        if instances is not None:       # first: the report shows the instances and their PR curve
            info.instance_summary = _write_instances(out, grid, instances, scene.ground_truth, eval_opts,
                                                     cfg.drivers.simulated, budget)
            info.instances = instances.reported(eval_opts.reporting_confidence)
        symptoms, _ = write_run_outputs(out, grid, observations, views, scene.ground_truth, eval_opts, info, budget)
    for name in budget.skipped:
        (run_dir / "plots" / name).unlink(missing_ok=True)
    if cfg.run.rerun and (run_dir / "recording.mcap").exists():
        from recorder.viewer import mcap_to_rrd
        from robot_model.urdf import build_urdf

        mcap_to_rrd(run_dir / "recording.mcap", run_dir / "viewer.rrd", urdf_text=build_urdf(cfg.robot))
    next_k = committed + 1
    faults = earlier_faults + [r.fault.name if r.HasField("fault") else r.message
                               for r in (loop.faults if loop else [])]
    owner.end(state, reason, next_viewpoint=next_k, coverage=grid.coverage(), mean_f1=f1, symptoms=len(symptoms),
              fault=None if outcome is None or outcome.fault is None else outcome.fault.name, faults=faults,
              plots_skipped=list(budget.skipped), stopped_by=outcome.stopped_by if outcome is not None else "failed",
              # outputs behind cut short by a stop (PlotBudget stop): a resume still draws what they left out
              loop_ended=status.get("loop_ended") if budget.skipped else None)
    return RunResult(state, reason, run_dir, len(views), grid.coverage(), f1, len(symptoms), faults)
