"""The live ROS 2 face of a run: a bus node that subscribes to our topics of one robot and republishes them,
converted (bus/ros2/convert.py, the same conversion as the rosbag2 export), as one ROS 2 node over rmw_zenoh.

ROS 2 names and types are the export's: /joint_states, /tf, /tf_static and /robot_description (both transient
local, as robot_state_publisher and static_transform_publisher offer them), /camera/<side>/image_raw,
/camera/<side>/camera_info, /perception/cloud and /map/cloud (PointCloud2), /map/symptoms (MarkerArray),
/planning/views (PoseArray); `/camera/<side>/image_raw/compressed` carries the JPEG images of a JPEG
recording being replayed, or, for raw images, a JPEG of each one while a ROS subscription asks for it (encoded
on a thread of its own, newest wins, so a JPEG never holds up image_raw).

Images go from our bus's bytes to their CDR without a protobuf decode (image_wire.py reads the fields, the
pixels stay a view of the payload; cdr_writer.py writes the CDR head): the CDR head and the pixels are written
once, into a shared-memory buffer with `[ros2] shared_memory` (bus/shm.py Pool.spliced: local ROS nodes with
shared memory on read it without a socket copy each) or into one bytes object put as it is. At 1440x1080 rgb8
the generic path (decode, dict, rosbags' serializer) copies 4.7 MB four more times a frame, on the thread and
under the GIL the drivers beside the bridge share. A payload that reader does not take goes the generic way.

The direct face: where a publisher of the images runs in the bridge's process (`inspect --ros2`, `drivers
--ros2`, the row run: the camera service beside the bridge), the bridge does not read them back from our bus.
It taps that publisher (bus/taps.py): right after each put, on the publisher's thread, it gets the very
payload our bus carried and writes the ROS image from it (no copy out of shared memory, no thread hop, no
newest-wins queue). It does not subscribe to a key published here when it starts (so, with nobody of ours
reading, our publisher does not put the frames at all, only hands them to the tap: bus.node.Publisher.unmatched),
and its subscription of a key whose publisher comes up here later drops that publisher's samples unread (that
publisher then puts every frame, into shared memory, for this subscription). So the ROS face is still derived from
what our bus published (the same bytes: stamps, frame ids, order), one message per message. Images published
in another process (a drivers process of its own, a replay's recorded bytes) keep the subscribing path. The
limits: a key published both in this process and in another reaches ROS 2 only from this one (a robot has one
camera driver), and a publisher here that goes away (the drivers stopped) is not replaced by another's.
Joint states (the arm's 100 Hz stream) are converted as the export converts them and their CDR written by hand
too (cdr_writer.py: the stream's layout cached, 6.5-11 us a message instead of ~90 through rosbags).

Our bus stays the source of truth: the bridge only reads it (its own Zenoh session on the bus) and writes
the ROS domain through another session (bus.ros2.node: router, domain, rmw_zenoh's environment), so nothing
of ROS enters our bus and none of our protobuf topics enter the ROS graph. Images are newest-wins (the newest
NEWEST_IMAGES wait; a slow ROS side never backs up our bus); everything else is FIFO and bounded (drops are counted in `stats`). A
bridge that starts after the drivers asks the latched topics' publishers (bus/latched.py) for what they
published before it (static transforms, calibration), as the recorder does.
"""
from __future__ import annotations

import logging
import threading
import time
from collections import Counter
from dataclasses import dataclass

from bus import codec, taps, topics
from bus.latched import fetch_latched
from bus.node import Node
from bus.ros2 import convert, cdr_writer, image_wire, localization, names
from bus.ros2.names import DEFAULT_QOS, LATCHED_QOS
from bus.ros2.node import Publisher, Ros2Config, Ros2Context, Ros2Node
from bus.session import BusConfig

log = logging.getLogger(__name__)

JPEG_QUALITY = 90
# camera streams: the newest few frames wait for the bridge, older ones drop. A 1-frame slot dropped a frame
# whenever the bridge's thread was descheduled as the next one came: back to back at load ~35, ROS 2 got
# 0.88-0.90x of our bus's rate beside it with 1, 0.91-0.97x with 3 (alternating, one run). With frames in shared
# memory (bus/shm.py) our bus delivers them faster than the bridge's thread is scheduled at load ~30 (back to
# back 134-149/s beside it): 3 gave ROS 2 0.64x of that, 8 gave 0.92x (two repetitions each, one run). The
# samples waiting are references into the sender's shared-memory pool (8 x 4.7 MB of its 128 MiB), not copies.
NEWEST_IMAGES = 8
# streams handed over by a tap on a publisher in this process (bus/taps.py) instead of read back from our bus:
# the images (4.7 MB a frame at 1440x1080 rgb8); the rest is small and keeps the subscription (a joint state
# converted on the arm's streaming thread would cost it ~10-20 us a message at 100 Hz for nothing)
DIRECT_TYPES = (image_wire.RAW_IMAGE, image_wire.COMPRESSED_IMAGE)


def _joint_state_cdr(f: dict) -> bytes:
    h = f["header"]
    return cdr_writer.joint_state(h["stamp"]["sec"], h["stamp"]["nanosec"], h["frame_id"], f["name"], f["position"],
                                  f["velocity"], f["effort"])


# converted messages (convert.py's complete dicts) whose CDR is written by hand, not by rosbags' generic serializer
_CDR_WRITERS = {"sensor_msgs/msg/JointState": _joint_state_cdr}


@dataclass(frozen=True)
class Route:
    """One bus topic mirrored to ROS 2."""
    topic: topics.Topic
    ros_topic: str
    ros_type: str


def routes() -> list[Route]:
    """Every bus stream with a ROS 2 counterpart, with its ROS name and type (as the export names them)."""
    out = []
    for t in topics.ALL:
        name = t.message_type.DESCRIPTOR.full_name
        if t.is_query or name not in convert.CONVERTERS:
            continue
        ros_topic = convert.ros_topic(t.key("r"), name)
        out.append(Route(t, ros_topic, convert.ROS_TYPES[name]))
    return out


def ros_topics() -> list[str]:
    """The ROS 2 topics the bridge can publish (what `[ros2] topics` may choose from)."""
    names_ = {r.ros_topic for r in routes()} | {convert.ROBOT_DESCRIPTION_TOPIC}
    names_ |= {r.ros_topic + "/compressed" for r in routes() if r.ros_type == "sensor_msgs/msg/Image"}
    return sorted(names_)


class Ros2Bridge(Node):
    """Mirrors one robot's bus topics as a ROS 2 node. `open()` joins both sides; `close()` leaves both.

    robot_description: the URDF text to publish (latched) on /robot_description, or None.
    robot: whose topics to mirror (default bus.robot; "*": any robot's, e.g. a recording being replayed).
    role: how to join our bus (bus.rendezvous): "member" beside a running hub, "auto" before a replay.
    direct: tap the image publishers of this process (the direct face, module docstring); False: read every
        image back from our bus, as a bridge in a process of its own does (benchmarks/ros2.py compares them).
    `ready` is set once both sides are up (or `error` says why not).
    """

    def __init__(self, bus: BusConfig, ros2: Ros2Config, robot_description: str | None = None,
                 robot: str | None = None, role: str = "member", direct: bool = True):
        super().__init__("ros2_bridge", bus, role=role)
        self.ros2 = ros2
        self.robot = robot or bus.robot
        self.robot_description = robot_description
        self.ctx: Ros2Context | None = None
        self.ros_node: Ros2Node | None = None
        self.stats: Counter = Counter()          # ROS topic -> messages published; "error:<topic>" -> failures
        self._pubs: dict[tuple[str, str], Publisher] = {}
        self._lock = threading.Lock()
        self._last_forward = time.monotonic()
        self._jpeg = _JpegWorker(self)
        self._map_watch: localization.MapOdomWatch | None = None
        self._taps: list[int] = []
        self._direct = direct
        self.direct: Counter = Counter()         # bus key -> messages handed over by a tap (not subscribed)
        wanted = set(ros2.topics)
        unknown = wanted - set(ros_topics())
        if unknown:
            raise ValueError(f"[ros2] topics: unknown ROS topic(s) {', '.join(sorted(unknown))}; "
                             f"known: {', '.join(ros_topics())}")
        self._wanted = wanted

    def _enabled(self, ros_topic: str) -> bool:
        return not self._wanted or ros_topic in self._wanted

    def _publisher(self, ros_topic: str, ros_type: str) -> Publisher:
        key = (ros_topic, ros_type)
        with self._lock:
            pub = self._pubs.get(key)
            if pub is None:
                qos = LATCHED_QOS if ros_topic in convert.LATCHED_ROS_TOPICS else DEFAULT_QOS
                pub = self._pubs[key] = self.ros_node.publisher(ros_topic, ros_type, qos)  # type: ignore[union-attr]
            return pub

    def setup(self) -> None:
        self.ctx = Ros2Context(self.ros2)
        self.ros_node = self.ctx.node(self.ros2.node_name)
        if self.robot_description is not None and self._enabled(convert.ROBOT_DESCRIPTION_TOPIC):
            pub = self._publisher(convert.ROBOT_DESCRIPTION_TOPIC, "std_msgs/msg/String")
            pub.publish({"data": self.robot_description})
            self.stats[convert.ROBOT_DESCRIPTION_TOPIC] += 1
        for r in routes():
            compressed = r.ros_topic + "/compressed" if r.ros_type == "sensor_msgs/msg/Image" else ""
            wanted = [(t, ty) for t, ty in ((r.ros_topic, r.ros_type),
                                            (compressed, "sensor_msgs/msg/CompressedImage")) if t and self._enabled(t)]
            for ros_topic, ros_type in wanted:
                self._publisher(ros_topic, ros_type)       # declared now: `ros2 topic list` shows it at once
            if not wanted:
                continue
            key, skip = r.topic.key(self.robot), None
            if self._direct and r.topic.message_type.DESCRIPTOR.full_name in DIRECT_TYPES:
                # images of a publisher in this process: handed over as it puts them (the tap, registered
                # first so that no frame falls between it and the subscription), not read back from our bus
                self._taps.append(taps.add(key, self._tapped))
                if taps.has_publisher(key):
                    continue                # published here (the drivers beside us): no subscription at all
                skip = taps.has_publisher   # one declared here later: its samples are skipped unread
            self.subscribe_raw(key, self._forward, newest_only=r.topic.newest_only, newest=NEWEST_IMAGES, skip=skip)
        if self.ros2.map_odom == "auto":        # the robot's localization may own map -> odom (localization.py)
            own = {p.gid for p in self._pubs.values()}
            self._map_watch = localization.MapOdomWatch(self.ros_node, own, self.ros2.robot_map_frame,
                                                        topic=self.ros2.robot_tf_topic())
        # state published before the bridge started (static transforms, calibration): ask its publishers
        for key, payload, type_name in fetch_latched(self.session, self.robot):
            self._forward(key, payload, type_name, 0)
        self.ready.set()

    def _tapped(self, key: str, payload: bytes, type_name: str) -> None:
        """An image a publisher of this process just put on our bus (bus/taps.py, on its thread)."""
        if not self.stop_event.is_set():
            self.direct[key] += 1
            self._forward(key, payload, type_name, 0)

    def _forward(self, key: str, payload: bytes, type_name: str, receive_ns: int) -> None:  # noqa: ARG002
        conv = convert.CONVERTERS.get(type_name)
        if conv is None or self.stop_event.is_set():
            return
        self._last_forward = time.monotonic()
        ros_topic = convert.ros_topic(key, type_name)
        try:
            if type_name in (image_wire.RAW_IMAGE, image_wire.COMPRESSED_IMAGE) and \
                    self._forward_image(ros_topic, type_name, payload):
                return
            msg = codec.decode(type_name, payload)
            if self._enabled(ros_topic):
                ros_type, fields = conv(msg)
                if self.robot_owns_map_odom:
                    fields = localization.relocalize(ros_type, fields, self.ros2.robot_map_frame)
                writer = _CDR_WRITERS.get(ros_type)
                pub = self._publisher(ros_topic, ros_type)
                if writer is not None:
                    pub.publish_cdr(writer(fields))
                else:
                    pub.publish(fields)
                self.stats[ros_topic] += 1
            if type_name == image_wire.RAW_IMAGE:
                self._maybe_compressed(ros_topic + "/compressed", payload)
        except Exception as e:  # noqa: BLE001 - one bad message must not stop the bridge
            self.stats[f"error:{ros_topic}"] += 1
            log.warning("ros2 bridge: %s: %s", ros_topic, e)

    @property
    def robot_owns_map_odom(self) -> bool:
        """Whether map -> odom is the robot's ([ros2] map_odom "robot", or "auto" and another one was seen)."""
        return self.ros2.map_odom == "robot" or (self._map_watch is not None and self._map_watch.seen.is_set())

    def _forward_image(self, ros_topic: str, type_name: str, payload: bytes) -> bool:
        """An image from its protobuf bytes straight to its CDR (the pixels copied once); False when the payload
        is not one image_wire reads (then the generic path decodes it, and names what is wrong)."""
        try:
            w = image_wire.parse(type_name, payload)
        except image_wire.WireError:
            return False
        if self._enabled(ros_topic):
            n = w.data.nbytes
            if type_name == image_wire.RAW_IMAGE:
                head = cdr_writer.image_head(w.sec, w.nanosec, w.frame_id, w.height, w.width, w.encoding, 0, w.step, n)
            else:
                head = cdr_writer.compressed_image_head(w.sec, w.nanosec, w.frame_id, w.format, n)
            pub = self._publisher(ros_topic, convert.ROS_TYPES[type_name])
            if isinstance(payload, (bytes, bytearray)) and w.data_is_tail(payload):
                pub.publish_cdr_spliced(head, payload, w.data_start)    # the pixels copied once, from `payload`
            else:
                pub.publish_cdr(b"".join((head, w.data)))
            self.stats[ros_topic] += 1
        if type_name == image_wire.RAW_IMAGE:
            self._maybe_compressed(ros_topic + "/compressed", payload)
        return True

    def wait_idle(self, idle_s: float, timeout_s: float) -> bool:
        """Wait until no bus message arrived for `idle_s` seconds (what was queued is forwarded), at most
        `timeout_s`; whether it went idle."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if time.monotonic() - self._last_forward >= idle_s:
                return True
            time.sleep(min(idle_s / 5, 0.05))
        return False

    def _maybe_compressed(self, ros_topic: str, payload: bytes) -> None:
        """A JPEG of a raw image (its RawImage bytes), only while someone in the ROS graph subscribes to it
        (encoding costs): handed to the JPEG thread."""
        if not self._enabled(ros_topic):
            return
        pub = self._publisher(ros_topic, "sensor_msgs/msg/CompressedImage")
        if pub.subscription_count() == 0:
            return
        self._jpeg.offer(ros_topic, pub, payload)

    def _publish_jpeg(self, ros_topic: str, pub: Publisher, payload: bytes) -> None:
        try:
            _ros_type, fields = convert.compressed_from_raw(codec.decode(image_wire.RAW_IMAGE, payload), JPEG_QUALITY)
            pub.publish(fields)
            self.stats[ros_topic] += 1
        except Exception as e:  # noqa: BLE001 - one bad image must not stop the bridge
            self.stats[f"error:{ros_topic}"] += 1
            log.warning("ros2 bridge: %s: %s", ros_topic, e)

    def teardown(self) -> None:
        for handle in self._taps:               # before the ROS side closes: no publisher thread comes in after
            taps.remove(handle)
        self._taps.clear()
        self._jpeg.close()                      # encodes what it holds first (a replay's last frame)
        if self.ctx is not None:
            self.ctx.close()
            self.ctx = None


def halt(bridge: Ros2Bridge, thread: threading.Thread, timeout_s: float = 10.0, grace_s: float | None = None) -> None:
    """Stop a bridge running on `thread` (run_in_thread) that may still be starting, within about timeout_s:
    its stop event set, and, if its thread is not done within grace_s (default half of timeout_s), its bus
    session closed, which ends a query on our bus that thread waits in (the latched topics'), then the
    thread joined. A daemon thread still inside Zenoh when the interpreter finalizes aborts the process
    ("FATAL: exception not rethrown", exit 134): a Ctrl-C during `replay --ros2`'s start did that."""
    grace_s = timeout_s / 2 if grace_s is None else min(grace_s, timeout_s)
    bridge.stop()
    thread.join(grace_s)
    if thread.is_alive():
        try:
            bridge.close()          # its own thread's close, racing this one, finds it closed
        except Exception:  # noqa: BLE001 - stopping must not raise over an interrupt
            log.debug("ros2 bridge: close while starting failed", exc_info=True)
        thread.join(timeout_s - grace_s)


class _JpegWorker:
    """The bridge's JPEG encoder thread: one pending raw image per compressed topic, the newest (a slow
    encoder skips frames, it never queues them or delays image_raw). Started on the first image offered."""

    def __init__(self, bridge: Ros2Bridge):
        self._bridge = bridge
        self._pending: dict[str, tuple[Publisher, bytes]] = {}
        self._cv = threading.Condition()
        self._closing = False
        self._thread: threading.Thread | None = None
        self.skipped: Counter = Counter()       # compressed topic -> raw images not encoded (a newer one came)

    def offer(self, ros_topic: str, pub: Publisher, payload: bytes) -> None:
        with self._cv:
            if self._closing:
                return
            if ros_topic in self._pending:
                self.skipped[ros_topic] += 1
            self._pending[ros_topic] = (pub, payload)
            if self._thread is None:
                self._thread = threading.Thread(target=self._run, name="ros2_bridge:jpeg", daemon=True)
                self._thread.start()
            self._cv.notify()

    def _run(self) -> None:
        while True:
            with self._cv:
                while not self._pending and not self._closing:
                    self._cv.wait()
                if not self._pending:
                    return
                ros_topic, (pub, payload) = self._pending.popitem()
            self._bridge._publish_jpeg(ros_topic, pub, payload)

    def close(self, timeout_s: float = 10.0) -> None:
        """Encode what is pending, then stop the thread."""
        with self._cv:
            self._closing = True
            self._cv.notify()
        if self._thread is not None:
            self._thread.join(timeout_s)
