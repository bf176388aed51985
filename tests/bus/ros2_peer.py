"""An rmw_zenoh peer written from rmw_zenoh's design document (docs/design.md: "Graph Cache", "Topic and
Service name mapping to Zenoh key expressions", "Publishers"/attachments), NOT from bus/ros2: it shares no
code with what it checks. It opens its own Zenoh session (loopback only), reads the ROS graph from liveliness
tokens, subscribes to topics by their data key expressions, decodes the attachment with zenoh-ext's own
deserializer and the payload with rosbags' CDR.

    <domain>/<topic without leading slash>/<pkg>::msg::dds_::<Name>_/<RIHS01_...>        (data)
    @ros2_lv/<domain>/<zid>/<nid>/<eid>/<NN|MP|MS|SS|SC>/<enclave>/<ns>/<node>[/<topic>/<type>/<hash>/<qos>]
"""
from __future__ import annotations

import json
import threading
import time
from dataclasses import dataclass

import zenoh
import zenoh.ext

# what the bridge's publishers must announce: ROS topic -> (DDS type name, RIHS01 as published by ROS 2
# (Jazzy/Kilted) implementations; not computed here, None: not checked)
EXPECTED = {
    "/joint_states": ("sensor_msgs::msg::dds_::JointState_",
                      "RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e"),
    "/tf": ("tf2_msgs::msg::dds_::TFMessage_",
            "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087"),
    "/tf_static": ("tf2_msgs::msg::dds_::TFMessage_",
                   "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087"),
    "/robot_description": ("std_msgs::msg::dds_::String_",
                           "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"),
    "/camera/left/image_raw": ("sensor_msgs::msg::dds_::Image_",
                               "RIHS01_d31d41a9a4c4bc8eae9be757b0beed306564f7526c88ea6a4588fb9582527d47"),
    "/camera/right/image_raw": ("sensor_msgs::msg::dds_::Image_",
                                "RIHS01_d31d41a9a4c4bc8eae9be757b0beed306564f7526c88ea6a4588fb9582527d47"),
    "/camera/left/image_raw/compressed": (
        "sensor_msgs::msg::dds_::CompressedImage_",
        "RIHS01_15640771531571185e2efc8a100baf923961a4d15d5569652e6cb6691e8e371a"),
    "/camera/left/camera_info": ("sensor_msgs::msg::dds_::CameraInfo_",
                                 "RIHS01_b3dfd68ff46c9d56c80fd3bd4ed22c7a4ddce8c8348f2f59c299e73118e7e275"),
    "/map/cloud": ("sensor_msgs::msg::dds_::PointCloud2_",
                   "RIHS01_9198cabf7da3796ae6fe19c4cb3bdd3525492988c70522628af5daa124bae2b5"),
    "/map/symptoms": ("visualization_msgs::msg::dds_::MarkerArray_", None),
    "/planning/views": ("geometry_msgs::msg::dds_::PoseArray_", None),
}


@dataclass(frozen=True)
class GraphEntity:
    zid: str
    node_id: str
    entity_id: str
    kind: str
    enclave: str
    namespace: str
    node: str
    topic: str = ""
    dds_type: str = ""
    type_hash: str = ""
    qos: str = ""

    @property
    def ros_type(self) -> str:
        # sensor_msgs::msg::dds_::JointState_ -> sensor_msgs/msg/JointState
        pkg, sub, dds, name = self.dds_type.split("::")
        assert dds == "dds_" and name.endswith("_"), self.dds_type
        return f"{pkg}/{sub}/{name[:-1]}"

    @property
    def durability(self) -> str:
        # QoS: reliability:durability:history,depth:... ; empty = default (volatile); "1" = transient local
        return {"": "volatile", "2": "volatile", "1": "transient_local"}[self.qos.split(":")[1]]


def parse_token(key: str) -> GraphEntity:
    parts = key.split("/")
    if parts[0] != "@ros2_lv":
        raise ValueError(key)
    unmangle = lambda s: "" if s == "%" else s.replace("%", "/")  # noqa: E731
    kind = parts[5]
    ent = dict(zid=parts[2], node_id=parts[3], entity_id=parts[4], kind=kind, enclave=unmangle(parts[6]),
               namespace=unmangle(parts[7]) or "/", node=unmangle(parts[8]))
    if kind != "NN":
        ent.update(topic=unmangle(parts[9]), dds_type=parts[10], type_hash=parts[11], qos=parts[12])
    return GraphEntity(**ent)


def loopback_config(connect: list[str], listen: list[str] | None = None,
                    shared_memory: bool | None = None) -> zenoh.Config:
    """shared_memory: None leaves Zenoh's default (on); False is rmw_zenoh's default session config."""
    c = zenoh.Config()
    for k, v in (("mode", "peer"), ("scouting/multicast/enabled", False), ("scouting/gossip/enabled", True),
                 ("listen/endpoints", listen if listen is not None else ["tcp/127.0.0.1:0"]),
                 ("connect/endpoints", connect)):
        c.insert_json5(k, json.dumps(v))
    if shared_memory is not None:
        c.insert_json5("transport/shared_memory/enabled", json.dumps(shared_memory))
    return c


@dataclass
class Received:
    topic: str
    ros_type: str
    message: object
    sequence_number: int
    source_timestamp_ns: int
    gid: bytes
    key: str
    shared_memory: bool = False      # the payload came as a Zenoh shared-memory buffer


class Ros2Peer:
    """A ROS-2-graph observer and subscriber. Use as a context manager (its session closes)."""

    def __init__(self, connect: list[str], domain_id: int = 0, listen: list[str] | None = None,
                 distro: str = "jazzy", shared_memory: bool | None = None):
        from rosbags.typesys import Stores, get_typestore
        self.domain = domain_id
        self.connect = list(connect)
        self.store = get_typestore(getattr(Stores, f"ROS2_{distro.upper()}"))
        self.session = zenoh.open(loopback_config(connect, listen, shared_memory))
        self.received: list[Received] = []
        self.lock = threading.Lock()
        self.no_attachment = 0
        self._subs = []
        self._tokens = []
        self._zid = str(self.session.zid())
        self._next_id = 1
        # this peer is a ROS node too: /ros2_peer, node id 0
        self._tokens.append(self.session.liveliness().declare_token(
            f"@ros2_lv/{domain_id}/{self._zid}/0/0/NN/%/%/ros2_peer"))

    def graph(self, timeout: float = 2.0) -> list[GraphEntity]:
        out = []
        for reply in self.session.liveliness().get(f"@ros2_lv/{self.domain}/**", timeout=timeout):
            if reply.ok is not None:
                out.append(parse_token(str(reply.ok.key_expr)))
        return out

    def wait_graph(self, predicate, timeout: float = 20.0) -> list[GraphEntity]:
        deadline = time.monotonic() + timeout
        g: list[GraphEntity] = []
        while time.monotonic() < deadline:
            g = self.graph()
            if predicate(g):
                return g
            time.sleep(0.1)
        raise AssertionError(f"graph condition not met within {timeout} s; graph: {g}")

    def subscribe(self, pub: GraphEntity, transient_local: bool = False) -> None:
        """Subscribe to what the publisher `pub` (from the graph) sends, as an rmw_zenoh subscription would,
        announcing the subscription (an MS token) in the graph."""
        mangled = pub.topic.replace("/", "%")
        qos = ":1:,1:,:,:,," if transient_local else "::,10:,:,:,,"
        self._tokens.append(self.session.liveliness().declare_token(
            f"@ros2_lv/{self.domain}/{self._zid}/0/{self._next_id}/MS/%/%/ros2_peer/{mangled}/{pub.dds_type}/"
            f"{pub.type_hash}/{qos}"))
        self._next_id += 1
        key = f"{self.domain}/{pub.topic.lstrip('/')}/{pub.dds_type}/{pub.type_hash}"
        ros_type = pub.ros_type

        def on_sample(s: zenoh.Sample) -> None:
            if s.attachment is None:
                with self.lock:
                    self.no_attachment += 1
                return
            seq, ts, gid = zenoh.ext.z_deserialize(tuple[zenoh.ext.Int64, zenoh.ext.Int64, bytes], s.attachment)
            msg = self.store.deserialize_cdr(s.payload.to_bytes(), ros_type)
            with self.lock:
                self.received.append(Received(pub.topic, ros_type, msg, int(seq), int(ts), bytes(gid),
                                              str(s.key_expr), s.payload.as_shm() is not None))

        if transient_local:
            sub = zenoh.ext.declare_advanced_subscriber(
                self.session, key, on_sample, history=zenoh.ext.HistoryConfig(detect_late_publishers=True))
        else:
            sub = self.session.declare_subscriber(key, on_sample)
        self._subs.append(sub)

    def serve(self, service: str, dds_type: str, handler, response_type: str) -> list:
        """A ROS 2 service server as design.md describes one ("Service Servers": a Zenoh queryable on the
        service's key expression, any type hash; the request's attachment names its sequence number and the
        client's GID, which the reply carries back): `handler(request, seq, gid, key) -> response message`.
        Returns the list the requests are appended to as (key, seq, ts, gid, request)."""
        seen: list = []
        key = f"{self.domain}/{service.lstrip('/')}/{dds_type}/*"
        token = (f"@ros2_lv/{self.domain}/{self._zid}/0/{self._next_id}/SS/%/%/ros2_peer/"
                 f"{service.replace('/', '%')}/{dds_type}/RIHS01_unchecked/::,10:,:,:,,")
        self._next_id += 1
        self._tokens.append(self.session.liveliness().declare_token(token))
        request_type = response_type.replace("_Response", "_Request")

        def on_query(q) -> None:
            seq, ts, gid = zenoh.ext.z_deserialize(tuple[zenoh.ext.Int64, zenoh.ext.Int64, bytes], q.attachment)
            req = self.store.deserialize_cdr(q.payload.to_bytes(), request_type)
            with self.lock:
                seen.append((str(q.key_expr), int(seq), int(ts), bytes(gid), req))
            resp = handler(req, int(seq), bytes(gid), str(q.key_expr))
            att = zenoh.ext.z_serialize((zenoh.ext.Int64(int(seq)), zenoh.ext.Int64(time.time_ns()), bytes(gid)))
            q.reply(q.key_expr, bytes(self.store.serialize_cdr(resp, response_type)), attachment=att)
            q.drop()

        self._subs.append(self.session.declare_queryable(key, on_query, complete=True))
        return seen

    def register_msg(self, name: str, text: str) -> None:
        """Teach the peer's rosbags store a message type from its .msg text (e.g. an action's generated types)."""
        from rosbags.typesys import get_types_from_msg
        self.store.register(get_types_from_msg(text, name))

    def messages(self, topic: str) -> list[Received]:
        with self.lock:
            return [r for r in self.received if r.topic == topic]

    def wait_messages(self, topic: str, n: int = 1, timeout: float = 20.0) -> list[Received]:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            got = self.messages(topic)
            if len(got) >= n:
                return got
            time.sleep(0.02)
        raise AssertionError(f"{topic}: {len(self.messages(topic))} of {n} messages within {timeout} s")

    def close(self) -> None:
        for s in self._subs + self._tokens:
            s.undeclare()
        self._subs.clear()
        self._tokens.clear()
        if not self.session.is_closed():
            self.session.close()

    def __enter__(self) -> "Ros2Peer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
