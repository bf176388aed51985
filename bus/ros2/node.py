"""A ROS 2 participant over rmw_zenoh, in plain Python: contexts (one Zenoh session each), nodes,
publishers and subscriptions that `ros2 node list`, `ros2 topic echo` and rmw_zenoh nodes see as their own.

How a context joins ROS 2 (as rmw_zenoh_cpp does, `zenoh_config.cpp` and its default session config):
peer mode, multicast scouting off, gossip on, connect to the router (`tcp/localhost:7447` by default), listen
on an ephemeral loopback port for direct peer-to-peer links; `ZENOH_SESSION_CONFIG_URI` (a Zenoh config file)
replaces that whole config and `ZENOH_CONFIG_OVERRIDE` (`key=json5 value;key=value...`) edits it;
`ROS_DOMAIN_ID` is the domain (0 if unset); `ZENOH_ROUTER_CHECK_ATTEMPTS` (1 if unset, 0: wait forever, < 0:
do not check) bounds how long to wait for a router before going on without one (peers keep retrying).

This session is always separate from our own bus's: ROS 2 is an extra face, and our protobuf topics never
enter the ROS graph.
"""
from __future__ import annotations

import json
import logging
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import zenoh
import zenoh.ext

from bus import shm
from bus.ros2 import attachment, localization, names, types
from bus.ros2.names import DEFAULT_QOS, QoS
from bus.session import open_session

log = logging.getLogger(__name__)

DEFAULT_ROUTER = "tcp/localhost:7447"
ENV_DOMAIN = "ROS_DOMAIN_ID"
ENV_SESSION_CONFIG = "ZENOH_SESSION_CONFIG_URI"
ENV_OVERRIDE = "ZENOH_CONFIG_OVERRIDE"
ENV_ROUTER_CHECK = "ZENOH_ROUTER_CHECK_ATTEMPTS"
HEARTBEAT_S = 0.1  # transient-local + reliable publishers announce their last sequence number (miss detection)


def _env_int(name: str, default: int) -> int:
    raw = os.environ.get(name, "").strip()
    if not raw:
        return default
    try:
        return int(raw)
    except ValueError:
        raise ValueError(f"${name}: must be an integer, got {raw!r}") from None


@dataclass
class Ros2Config:
    """How blightscout joins ROS 2 (`[ros2]` in the config file).

    Fields:
        enabled: publish the live run as a ROS 2 node (`--ros2` turns it on).
        domain_id: the ROS domain; None: $ROS_DOMAIN_ID, else 0.
        namespace: the node's namespace (relative topic names go below it; /joint_states etc. are absolute).
        node_name: the bridge node's name.
        router: the Zenoh router to join (rmw_zenoh's default tcp/localhost:7447); empty: none (peers only).
        connect: further endpoints to connect to (e.g. a peer on loopback, in tests).
        listen: where this session listens for peer-to-peer links (loopback, ephemeral port by default).
        distro: message definitions and type hashes of this ROS 2 distribution (jazzy, kilted, humble).
        topics: which ROS topics the bridge publishes (empty: all of them).
        shared_memory: Zenoh's same-host shared memory: this session takes shared-memory buffers and its
            publishers put messages of 64 KiB and more (images, clouds) from this process's pool (bus/shm.py),
            so local ROS nodes with shared memory on get them without a socket copy each. rmw_zenoh ships it
            off (`transport/shared_memory/enabled: false` in its default session and router configs); ROS
            nodes without it get ordinary copies, converted by Zenoh: nothing to configure on either side.
        shared_memory_pool_mb: that pool's size in MiB (the same pool as our bus's when the sizes agree).
        map_odom: who publishes map -> odom on /tf (bus/ros2/localization.py): "publish" (we do), "robot" (the
            robot's localization, e.g. Nav2's AMCL: we publish odom -> robot_map_frame and call our map that),
            "auto" (we do until another ROS node's map -> odom shows up on /tf, then as "robot").
        robot_map_frame: our inspection map's name on the ROS side while the robot owns map -> odom.
        robot_tf_namespace: where the robot's own tf is: empty, /tf (ROS 2's default); a namespace, /<ns>/tf.
            A Clearpath Jazzy robot's nodes (robot_state_publisher, the EKF, Nav2 as Clearpath launches it)
            remap /tf to tf and /tf_static to tf_static under the robot's namespace: "a200_0000" there. The
            map_odom "auto" watch reads the robot's map -> odom from it; our own tf stays on /tf and /tf_static
            (docs/base.md: why it does not join the robot's tree).
        session_config_uri: a Zenoh config file replacing the default session config; empty:
            $ZENOH_SESSION_CONFIG_URI.
        config_override: `key=value;...` edits applied last; empty: $ZENOH_CONFIG_OVERRIDE.
        router_check_attempts: seconds to wait for a router (1 s apart); None: $ZENOH_ROUTER_CHECK_ATTEMPTS, else
            1; 0 waits forever; < 0 does not check.
    """
    enabled: bool = False
    domain_id: int | None = None
    namespace: str = ""
    node_name: str = "blightscout"
    router: str = DEFAULT_ROUTER
    connect: list[str] = field(default_factory=list)
    listen: list[str] = field(default_factory=lambda: ["tcp/127.0.0.1:0"])
    distro: str = "jazzy"
    topics: list[str] = field(default_factory=list)
    shared_memory: bool = True
    shared_memory_pool_mb: int = shm.DEFAULT_POOL_MB
    map_odom: str = "auto"
    robot_map_frame: str = "blightscout_map"
    robot_tf_namespace: str = ""
    session_config_uri: str = ""
    config_override: str = ""
    router_check_attempts: int | None = None

    def __post_init__(self) -> None:
        if self.map_odom not in localization.MODES:
            raise ValueError(f"map_odom: one of {', '.join(localization.MODES)}, got {self.map_odom!r}")
        if (not self.robot_map_frame or self.robot_map_frame in (localization.MAP, localization.ODOM)
                or "/" in self.robot_map_frame):
            raise ValueError(f"robot_map_frame: a frame name other than map and odom, got {self.robot_map_frame!r}")
        if self.domain_id is not None and not 0 <= int(self.domain_id) <= 232:
            raise ValueError(f"domain_id: must be 0-232, got {self.domain_id}")
        names.normalize_namespace(self.namespace)
        try:
            names.normalize_namespace(self.robot_tf_namespace)
        except ValueError as e:
            raise ValueError(f"robot_tf_namespace: {e}") from None
        if not self.node_name or "/" in self.node_name:
            raise ValueError(f"node_name: a plain name without '/', got {self.node_name!r}")
        if self.shared_memory_pool_mb <= 0:
            raise ValueError(f"shared_memory_pool_mb: must be > 0, got {self.shared_memory_pool_mb}")
        if self.distro not in types.DISTROS:
            raise ValueError(f"distro: one of {', '.join(types.DISTROS)}, got {self.distro!r}")
        for ep in ([self.router] if self.router else []) + list(self.connect) + list(self.listen):
            if "/" not in ep:
                raise ValueError(f"endpoint {ep!r}: must look like tcp/localhost:7447")

    def robot_tf_topic(self) -> str:
        """The topic of the robot's own tf: /tf, or /<robot_tf_namespace>/tf."""
        return names.normalize_namespace(self.robot_tf_namespace).rstrip("/") + "/tf"

    def resolved_domain_id(self) -> int:
        d = self.domain_id if self.domain_id is not None else _env_int(ENV_DOMAIN, 0)
        if not 0 <= d <= 232:
            raise ValueError(f"${ENV_DOMAIN}: must be 0-232, got {d}")
        return d


def zenoh_config(cfg: Ros2Config) -> zenoh.Config:
    """The session config rmw_zenoh would use here: ours (loopback, the router), or the file named by
    session_config_uri / $ZENOH_SESSION_CONFIG_URI, then the override edits."""
    uri = cfg.session_config_uri or os.environ.get(ENV_SESSION_CONFIG, "")
    if uri:
        try:
            c = zenoh.Config.from_file(uri)
        except Exception as e:  # noqa: BLE001 - zenoh raises its own error type
            raise ValueError(f"Zenoh session config {uri}: {e}") from None
    else:
        c = zenoh.Config()
        connect = ([cfg.router] if cfg.router else []) + [e for e in cfg.connect if e != cfg.router]
        for key, value in (("mode", "peer"), ("scouting/multicast/enabled", False),
                           ("scouting/gossip/enabled", True), ("listen/endpoints", list(cfg.listen)),
                           ("connect/endpoints", connect),
                           ("connect/retry", {"period_init_ms": 100, "period_max_ms": 1000,
                                              "period_increase_factor": 1.5}),
                           ("transport/shared_memory/enabled", bool(cfg.shared_memory))):
            c.insert_json5(key, json.dumps(value))
    override = cfg.config_override or os.environ.get(ENV_OVERRIDE, "")
    for item in filter(None, (s.strip() for s in override.split(";"))):
        key, sep, value = item.partition("=")
        if not sep:
            raise ValueError(f"Zenoh config override {item!r}: must be key=value")
        try:
            c.insert_json5(key.strip(), value.strip())
        except Exception as e:  # noqa: BLE001
            raise ValueError(f"Zenoh config override {item!r}: {e}") from None
    return c


def _shm_enabled(config: zenoh.Config) -> bool:
    """Whether a session of this config takes shared memory (Zenoh's default: yes)."""
    try:
        return json.loads(config.get_json("transport/shared_memory/enabled")) is not False
    except Exception:  # noqa: BLE001 - a key Zenoh does not know: its default
        return True


@dataclass(frozen=True)
class MessageInfo:
    """What came with a received message: rmw_zenoh's attachment and our receive time (ns, UNIX epoch)."""
    sequence_number: int
    source_timestamp_ns: int
    publisher_gid: bytes
    received_ns: int
    key_expr: str


class Ros2Context:
    """One Zenoh session joined to a ROS 2 domain; nodes, publishers and subscriptions share it (and its
    entity id counter, as an rmw_zenoh context does). Close it (or use `with`) when done."""

    def __init__(self, cfg: Ros2Config | None = None, session: zenoh.Session | None = None):
        self.cfg = cfg or Ros2Config()
        self.domain_id = self.cfg.resolved_domain_id()
        self._owns = session is None
        config = zenoh_config(self.cfg) if session is None else None
        self.session = session if session is not None else open_session(config=config)
        self.zid = str(self.session.zid())
        # large messages from shared memory: [ros2] shared_memory, unless the session's own config (a file from
        # ZENOH_SESSION_CONFIG_URI, an override) has it off: then a buffer would only be copied out again
        session_shm = self.cfg.shared_memory and (config is None or _shm_enabled(config))
        if self.cfg.shared_memory and not session_shm:
            log.info("ros2: shared memory is off in the Zenoh session config (%s); messages go over the socket",
                     ENV_SESSION_CONFIG if (self.cfg.session_config_uri or os.environ.get(ENV_SESSION_CONFIG))
                     else ENV_OVERRIDE)
        self.shm = shm.pool(self.cfg.shared_memory_pool_mb) if session_shm else None
        self._ids = 0
        self._lock = threading.Lock()
        self._nodes: list[Ros2Node] = []
        self._graph: set[str] = set()
        self._graph_version = 0         # bumped on every token change: count()'s cache is valid while it stays
        self._counts: dict[tuple, tuple[int, int]] = {}
        self._graph_sub = self.session.liveliness().declare_subscriber(
            names.graph_keyexpr(self.domain_id), self._on_token, history=True)
        self.router_seen = self._check_router()

    def _on_token(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        with self._lock:
            if sample.kind == zenoh.SampleKind.DELETE:
                self._graph.discard(key)
            else:
                self._graph.add(key)
            self._graph_version += 1

    def graph(self) -> list[str]:
        """The liveliness tokens of this ROS domain seen so far (every node, publisher, subscription...)."""
        with self._lock:
            return sorted(self._graph)

    def count(self, kind: str, fq_topic: str, ros_type: str | None = None) -> int:
        """How many entities of `kind` (names.PUBLISHER, names.SUBSCRIPTION...) on `fq_topic` (of `ros_type`)
        the graph holds, this context's own included. Counted once per change of the graph (the bridge asks
        for every raw image whether anyone subscribes to its JPEG topic: a scan of every token of a large ROS
        graph each time otherwise)."""
        query = (kind, fq_topic, ros_type)
        with self._lock:
            version = self._graph_version
            cached = self._counts.get(query)
            if cached is not None and cached[0] == version:
                return cached[1]
            graph = list(self._graph)
        want = names.mangle(fq_topic)
        dds = names.dds_type_name(ros_type) if ros_type else None
        n = 0
        for key in graph:
            parts = key.split("/")
            if len(parts) >= 13 and parts[5] == kind and parts[9] == want and (dds is None or parts[10] == dds):
                n += 1
        with self._lock:
            if len(self._counts) >= 256:
                self._counts.clear()
            self._counts[query] = (version, n)
        return n

    def _check_router(self) -> bool:
        attempts = self.cfg.router_check_attempts
        if attempts is None:
            attempts = _env_int(ENV_ROUTER_CHECK, 1)
        if attempts < 0:
            return False
        n = 0
        while True:
            if self.session.info.routers_zid():
                return True
            n += 1
            if attempts and n >= attempts:
                log.warning("ros2: no Zenoh router reached (%s); going on without one: ROS 2 nodes elsewhere "
                            "will not discover this one until a router runs (ros2 run rmw_zenoh_cpp rmw_zenohd)",
                            self.cfg.router or "none configured")
                return False
            time.sleep(1.0)

    def next_id(self) -> int:
        with self._lock:
            i = self._ids
            self._ids += 1
            return i

    def node(self, name: str, namespace: str | None = None, enclave: str = "") -> Ros2Node:
        """A new node in this context (namespace: the config's by default)."""
        n = Ros2Node(self, name, self.cfg.namespace if namespace is None else namespace, enclave)
        self._nodes.append(n)
        return n

    def close(self) -> None:
        for n in list(self._nodes):
            n.close()
        self._nodes.clear()
        try:
            self._graph_sub.undeclare()
        except zenoh.ZError:
            pass
        if self._owns and not self.session.is_closed():
            self.session.close()

    def __enter__(self) -> Ros2Context:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class Ros2Node:
    """A ROS 2 node: a liveliness token (NN) plus its publishers and subscriptions."""

    def __init__(self, ctx: Ros2Context, name: str, namespace: str = "", enclave: str = ""):
        if not name or "/" in name:
            raise ValueError(f"ROS node name {name!r}: a plain name without '/'")
        self.ctx = ctx
        self.name = name
        self.namespace = names.normalize_namespace(namespace)
        self.enclave = enclave
        self.id = ctx.next_id()
        self.token_key = names.node_token(ctx.domain_id, ctx.zid, self.id, self.namespace, name, enclave)
        self._token = ctx.session.liveliness().declare_token(self.token_key)
        self._entities: list[Publisher | Subscription] = []
        self._closed = False

    @property
    def fully_qualified_name(self) -> str:
        return self.namespace.rstrip("/") + "/" + self.name

    def publisher(self, topic: str, ros_type: str, qos: QoS = DEFAULT_QOS) -> Publisher:
        """A publisher of `ros_type` on `topic` (relative names go under the node's namespace)."""
        p = Publisher(self, topic, ros_type, qos)
        self._entities.append(p)
        return p

    def subscription(self, topic: str, ros_type: str, callback: Callable[[Any, MessageInfo], None],
                     qos: QoS = DEFAULT_QOS) -> Subscription:
        """Call `callback(msg, info)` (on Zenoh's thread: keep it short) for every message on `topic`."""
        s = Subscription(self, topic, ros_type, callback, qos)
        self._entities.append(s)
        return s

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for e in reversed(self._entities):
            e.close()
        try:
            self._token.undeclare()
        except zenoh.ZError:
            pass  # the session is already closed


class _Entity:
    kind = ""

    def __init__(self, node: Ros2Node, topic: str, ros_type: str, qos: QoS):
        ctx = node.ctx
        self.node = node
        self.topic = names.resolve_topic(topic, node.namespace)
        self.ros_type = ros_type
        self.qos = qos
        self.distro = ctx.cfg.distro
        self.type_hash = types.type_hash(ros_type, self.distro)
        self.key_expr = names.topic_keyexpr(ctx.domain_id, self.topic, ros_type, self.type_hash)
        self.id = ctx.next_id()
        self.token_key = names.entity_token(self.kind, ctx.domain_id, ctx.zid, node.id, self.id, node.namespace,
                                            node.name, self.topic, ros_type, self.type_hash, qos, node.enclave)
        self.gid = names.gid(self.token_key)
        self._closed = False

    def _declare_token(self) -> None:
        self._token = self.node.ctx.session.liveliness().declare_token(self.token_key)

    def _undeclare(self, *objs) -> None:
        for o in objs:
            try:
                o.undeclare()
            except zenoh.ZError:
                pass


class Publisher(_Entity):
    """Publishes messages (rosbags objects or dicts, see types.build) as rmw_zenoh does: CDR payload,
    attachment (sequence number from 1, source timestamp, GID); transient local keeps the last `depth`
    messages for late subscribers (zenoh-ext AdvancedPublisher cache + publisher detection)."""
    kind = names.PUBLISHER

    def __init__(self, node: Ros2Node, topic: str, ros_type: str, qos: QoS = DEFAULT_QOS):
        super().__init__(node, topic, ros_type, qos)
        session = node.ctx.session
        reliable = qos.reliability == "reliable"
        kwargs: dict[str, Any] = {
            "congestion_control": zenoh.CongestionControl.BLOCK if reliable and qos.history == "keep_all"
            else zenoh.CongestionControl.DROP,
            "reliability": zenoh.Reliability.RELIABLE if reliable else zenoh.Reliability.BEST_EFFORT,
        }
        if qos.durability == "transient_local":
            kwargs["cache"] = zenoh.ext.CacheConfig(max_samples=max(qos.depth, 1))
            kwargs["publisher_detection"] = True
            if reliable:
                kwargs["sample_miss_detection"] = zenoh.ext.MissDetectionConfig(heartbeat=None,
                                                                               sporadic_heartbeat=HEARTBEAT_S)
        self._pub = zenoh.ext.declare_advanced_publisher(session, self.key_expr, **kwargs)
        self._declare_token()
        self._seq = 0
        self._lock = threading.Lock()

    @property
    def published(self) -> int:
        return self._seq

    def subscription_count(self) -> int:
        """Subscriptions of this topic and type in the ROS graph (e.g. to skip work nobody reads)."""
        return self.node.ctx.count(names.SUBSCRIPTION, self.topic, self.ros_type)

    def publish(self, msg: Any) -> None:
        """Serialize (CDR) and publish one message of this publisher's type (a rosbags object or a dict)."""
        self.publish_cdr(types.serialize(self.ros_type, msg, self.distro))

    def publish_cdr(self, data: bytes | bytearray | memoryview) -> None:
        """Publish an already serialized CDR message (a memoryview of a whole bytes/bytearray, as rosbags'
        serializer returns, is published from that object: no copy)."""
        if isinstance(data, memoryview):
            whole = data.obj if isinstance(data.obj, (bytes, bytearray)) else None
            data = whole if whole is not None and data.contiguous and data.nbytes == len(whole) else bytes(data)
        pool = self.node.ctx.shm
        self._put(pool.payload(data) if pool is not None else data)

    def publish_cdr_spliced(self, head: bytes, src: bytes | bytearray, start: int) -> None:
        """Publish the CDR message `head + src[start:]` (an image's CDR head and the pixels at the end of the
        payload they came in), the tail copied once: into a shared-memory buffer (bus.shm.Pool.spliced), or
        into one bytes object put as it is."""
        pool = self.node.ctx.shm
        self._put(pool.spliced(head, src, start) if pool is not None
                  else b"".join((head, memoryview(src)[start:])))

    def _put(self, payload) -> None:
        with self._lock:
            self._seq += 1
            att = attachment.encode(self._seq, time.time_ns(), self.gid)
            self._pub.put(payload, attachment=att)

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._undeclare(self._token, self._pub)


class Subscription(_Entity):
    """Receives messages of one topic (any type hash of the same type name, so other distributions' peers
    match), decodes them with rosbags and calls `callback(msg, info)`. Like rmw_zenoh it drops samples with
    no (or a malformed) attachment, counting them in `dropped`."""
    kind = names.SUBSCRIPTION

    def __init__(self, node: Ros2Node, topic: str, ros_type: str, callback: Callable[[Any, MessageInfo], None],
                 qos: QoS = DEFAULT_QOS):
        super().__init__(node, topic, ros_type, qos)
        self.callback = callback
        self.received = 0
        self.dropped = 0
        self.errors = 0
        session = node.ctx.session
        match = self.key_expr.rsplit("/", 1)[0] + "/*"
        if qos.durability == "transient_local":
            self._sub = zenoh.ext.declare_advanced_subscriber(
                session, match, self._on_sample,
                history=zenoh.ext.HistoryConfig(detect_late_publishers=True, max_samples=max(qos.depth, 1)),
                recovery=zenoh.ext.RecoveryConfig(periodic_queries=None, heartbeat=True)
                if qos.reliability == "reliable" else None)
        else:
            self._sub = session.declare_subscriber(match, self._on_sample)
        self._declare_token()

    def _on_sample(self, sample: zenoh.Sample) -> None:
        now = time.time_ns()
        try:
            att = attachment.decode(sample.attachment.to_bytes()) if sample.attachment is not None else None
        except ValueError:
            att = None
        if att is None:
            self.dropped += 1
            return
        try:
            # a view: rosbags slices off the 4-byte encapsulation, which copies a bytes object whole (4.7 MB
            # for a 1440x1080 image) and not a view; arrays in the message are (read-only) views of the payload
            msg = types.deserialize(self.ros_type, memoryview(sample.payload.to_bytes()), self.distro)
        except Exception:  # noqa: BLE001 - a malformed message from the network must not kill the callback thread
            self.errors += 1
            log.warning("ros2: %s: a message that does not decode as %s", self.topic, self.ros_type)
            return
        self.received += 1
        try:
            self.callback(msg, MessageInfo(att.sequence_number, att.source_timestamp_ns, att.gid, now,
                                           str(sample.key_expr)))
        except Exception:  # noqa: BLE001
            self.errors += 1
            log.exception("ros2: %s: subscription callback failed", self.topic)

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._undeclare(self._token, self._sub)
