"""`blightscout replay FILE --serve`: a recording stands in for the drivers node (REPLAYED drivers).

The node is named "drivers" and serves the drivers' interface from the recording, so that
`blightscout inspect --drivers attach` runs the whole loop against a recorded session, real or simulated:

- `arm/goal`: the arm "moves" to the recorded capture pose nearest the goal's end (largest joint difference,
  rad; ties: the earlier capture). It replies ok with that recorded joint state as `final_state` and says how
  far it is from the goal. There is no motion and no time law: only the recorded views can be served.
- `camera/capture`: publishes the capture recorded at the current pose (its left/right images, then its
  pairing message: the recorded bytes, on the recorded keys) and replies with its capture id.
- `arm/stop`, `arm/recover`: reply ok (nothing moves).
- `arm/joint_state`: the current pose at `joint_rate_hz`, restamped now (the loop waits for a fresh one).
- Latched channels (every `Topic.latched`: camera_info, tf_static) are republished generically, the first
  recorded message of each, at start and every `latched_period_s`, whatever their message type.

Pipeline, recorder and other streams of the recording are not published: the live pipeline makes its own.
Deterministic: the same goals get the same captures. Before serving, the node refuses a bus on which drivers
of the same robot are already alive (it would inject into that run).
"""
from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bus import topics
from bus.latched import latched_publisher
from bus.messages import ArmGoal, ArmGoalResult, CaptureReply, CaptureRequest, JointState, StereoCapture
from bus.node import Node, Publisher, alive_key
from bus.session import BusConfig
from bus.stereo import STEREO_TYPE
from recorder.captures import capture_images
from recorder.jpeg_reencode import restore_raw_images
from recorder.mcap_reader import RecordedMessage, iter_recording, recording_files

log = logging.getLogger(__name__)


class ReplayServeError(RuntimeError):
    """The recording cannot stand in for the drivers (no captures, or live drivers on the bus)."""


@dataclass
class ServeOptions:
    """How a recording serves as the drivers.

    robot: serve as this robot ("" = the recorded one).
    joint_rate_hz: how often the current pose is published on arm/joint_state.
    latched_period_s: how often the recorded latched channels (calibration, static transforms) are repeated.
    """
    robot: str = ""
    joint_rate_hz: float = 50.0
    latched_period_s: float = 2.0

    def __post_init__(self) -> None:
        if self.joint_rate_hz <= 0 or self.latched_period_s <= 0:
            raise ValueError("joint_rate_hz and latched_period_s: must be > 0")


@dataclass
class RecordedView:
    """One recorded capture: its pairing message, its images and the joint state at its trigger."""
    pairing: RecordedMessage
    images: list[RecordedMessage]
    q: np.ndarray
    joint_state: JointState
    capture_id: str


def _relative(key: str) -> str:
    parts = key.split("/", 2)
    return parts[2] if len(parts) == 3 and parts[0] == topics.PREFIX else key


def load_views(files: list[Path]) -> list[RecordedView]:
    """Every complete recorded capture with a joint state, in recorded order."""
    views = []
    for rec in iter_recording(files):
        if rec.schema_name != STEREO_TYPE or _relative(rec.topic) != topics.CAMERA_STEREO.relative():
            continue
        cap = StereoCapture.FromString(rec.data)
        if not cap.HasField("joint_state") or not cap.joint_state.position:
            continue
        images = [] if (cap.left.data and cap.right.data) else capture_images(files, rec)
        if not (cap.left.data and cap.right.data) and len(images) < 2:
            continue                       # an image of this capture was not recorded
        views.append(RecordedView(rec, images, np.asarray(cap.joint_state.position, float), cap.joint_state,
                                  cap.capture_id))
    return views


def _latched_messages(files: list[Path]) -> list[RecordedMessage]:
    """The first recorded message of every latched topic (by relative key, whatever its robot)."""
    latched = {t.relative() for t in topics.ALL if getattr(t, "latched", False)}
    first: dict[str, RecordedMessage] = {}
    for rec in iter_recording(files):
        if _relative(rec.topic) in latched:
            first.setdefault(rec.topic, rec)
    return list(first.values())


class ReplayDriversNode(Node):
    """Serves a recording as the drivers of `robot` (see the module doc). `served` lists the capture ids
    published, in order; `goals` the (goal id, recorded view index, joint distance rad) of each goal."""

    def __init__(self, path: str | Path, bus: BusConfig | None = None, options: ServeOptions | None = None,
                 role: str = "auto"):
        self.options = options or ServeOptions()
        self.path = Path(path)
        self.files = recording_files(self.path)
        self.views = load_views(self.files)
        if not self.views:
            raise ReplayServeError(f"{self.path}: no stereo capture with a joint state was recorded; "
                                   "nothing to serve")
        robots = {v.pairing.topic.split("/")[1] for v in self.views}
        robot = self.options.robot or (robots.pop() if len(robots) == 1 else (bus or BusConfig()).robot)
        bus = bus or BusConfig()
        if robot != bus.robot:
            from dataclasses import replace
            bus = replace(bus, robot=robot)
        super().__init__("drivers", bus, role)
        self.latched = _latched_messages(self.files)
        self.current = 0                          # index of the recorded view the arm is at
        self.served: list[str] = []
        self.goals: list[tuple[str, int, float]] = []
        self._lock = threading.Lock()
        self._pubs: dict[str, Publisher] = {}

    # ---- lifecycle -----------------------------------------------------------------------------------------
    def setup(self) -> None:
        n = sum(1 for r in self.session.liveliness().get(alive_key(self.bus.robot, "drivers"), timeout=1.0)
                if r.ok is not None)
        if n > 1:                                 # our own token is one of them
            raise ReplayServeError(f"drivers of robot {self.bus.robot!r} are already live on {self.bus.hub}: "
                                   "serving this recording there would inject into that run (use --robot NAME)")
        self._joint_pub = self.publisher(topics.ARM_JOINT_STATE)
        # latched state through latched publishers: a recorder that joins later fetches it (bus.latched)
        self._latched = []
        for rec in self.latched:
            topic = topics.by_key(rec.topic)
            self._latched.append((latched_publisher(self, topic), rec))
        self.serve(topics.ARM_GOAL, self._on_goal)
        self.serve(topics.ARM_STOP, self._on_hold)
        self.serve(topics.ARM_RECOVER, self._on_hold)
        self.serve(topics.CAMERA_CAPTURE, self._on_capture)
        self.ready.set()
        log.info("REPLAYED drivers of robot %r from %s: %d recorded views", self.bus.robot, self.path,
                 len(self.views))

    def spin(self) -> None:
        period = 1.0 / self.options.joint_rate_hz
        next_latched = 0.0
        seq = 0
        while not self.stop_event.wait(period):
            now = time.monotonic()
            if now >= next_latched:
                for pub, rec in self._latched:
                    pub.put_bytes(rec.data, rec.schema_name)
                next_latched = now + self.options.latched_period_s
            with self._lock:
                js = JointState()
                js.CopyFrom(self.views[self.current].joint_state)
            js.stamp_ns, js.seq = time.time_ns(), seq
            seq += 1
            self._joint_pub.put(js)

    # ---- services ------------------------------------------------------------------------------------------
    def nearest_view(self, q_goal: np.ndarray) -> tuple[int, float]:
        """(index, max |dq| rad) of the recorded view nearest `q_goal`; the earliest of equals."""
        d = [float(np.max(np.abs(v.q - q_goal))) if v.q.shape == q_goal.shape else np.inf for v in self.views]
        i = int(np.argmin(d))
        return i, d[i]

    def _on_goal(self, goal: ArmGoal) -> ArmGoalResult:
        if goal.trajectory.points:
            q_goal = np.asarray(goal.trajectory.points[-1].position, float)
        else:
            q_goal = np.asarray(goal.joint_target, float)
        i, dist = self.nearest_view(q_goal)
        res = ArmGoalResult(goal_id=goal.goal_id, ok=True)
        if goal.dry_run:
            res.message = f"REPLAYED drivers: dry run, nearest recorded view {i} is {dist:.3f} rad away"
            res.final_state.CopyFrom(self.views[self.current].joint_state)
            return res
        with self._lock:
            self.current = i
            self.goals.append((goal.goal_id, i, dist))
        res.message = f"REPLAYED drivers: at recorded view {i} ({dist:.3f} rad from the goal)"
        res.final_state.CopyFrom(self.views[i].joint_state)
        res.final_state.stamp_ns = time.time_ns()
        return res

    def _on_hold(self, goal: ArmGoal) -> ArmGoalResult:
        res = ArmGoalResult(goal_id=goal.goal_id, ok=True, message="REPLAYED drivers: holding (nothing moves)")
        res.final_state.CopyFrom(self.views[self.current].joint_state)
        return res

    def _on_capture(self, req: CaptureRequest) -> CaptureReply:
        with self._lock:
            view = self.views[self.current]
        for rec in [*view.images, view.pairing]:  # images first, then the pairing, as the drivers publish
            self._put(rec)
        self.served.append(view.capture_id)
        cap = StereoCapture.FromString(view.pairing.data)
        return CaptureReply(request_id=req.request_id, ok=True, capture_id=cap.capture_id,
                            trigger_seq=cap.trigger_seq, message="REPLAYED capture")

    # ---- publishing ----------------------------------------------------------------------------------------
    def _key(self, recorded_key: str) -> str:
        return f"{topics.PREFIX}/{self.bus.robot}/{_relative(recorded_key)}"

    def _put(self, rec: RecordedMessage) -> None:
        """Publish a recorded message on its key (under the served robot), with its type as attachment."""
        key = self._key(rec.topic)
        name, data = rec.schema_name, rec.data
        restored = restore_raw_images(rec.schema_name, rec.schema_data, rec.data) if rec.schema_data else None
        if restored is not None:
            name, _, data = restored
        pub = self._pubs.get(key)
        if pub is None:      # reliable (blocking) for every key: a served capture must arrive, it was asked for
            pub = self._pubs[key] = self.raw_publisher(key, name)
        pub.put_bytes(data, name)


def serve_main(path: str, bus: BusConfig, options: ServeOptions) -> int:
    """`blightscout replay FILE --serve`: serve until Ctrl-C/SIGTERM."""
    import signal

    node = ReplayDriversNode(path, bus, options)
    old = {s: signal.signal(s, lambda *_: node.stop()) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        node.open()
        print(f"REPLAYED drivers of robot {node.bus.robot!r} from {path} ({len(node.views)} recorded views) on "
              f"{node.bus.hub} ({node.joined_as}); Ctrl-C stops", flush=True)
        node.run()
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    print(f"served {len(node.served)} captures for {len(node.goals)} goals")
    return 0
