"""`blightscout export --ros2 IN.mcap OUT_DIR`: a recording as a ROS 2 bag, without ROS.

The bag is what `ros2 bag record -s mcap` writes: OUT_DIR/metadata.yaml (rosbag2 bagfile information,
version 5, storage `mcap`) and OUT_DIR/<name>_0.mcap whose channels carry `ros2msg` schemas and CDR payloads,
written with `mcap-ros2-support` (the MCAP project's ROS 2 writer). The message definitions are ROS 2 Humble's,
taken from `rosbags`' type store. Conversions (topics below the robot name; robot namespace dropped):

| recording                                   | ROS 2 topic                       | type                          |
|---------------------------------------------|-----------------------------------|-------------------------------|
| drivers/camera/<side>/image_raw RawImage    | /camera/<side>/image_raw          | sensor_msgs/msg/Image         |
|   ... CompressedImage (JPEG recording)      | /camera/<side>/image_raw/compressed | sensor_msgs/msg/CompressedImage |
| drivers/camera/<side>/camera_info           | /camera/<side>/camera_info        | sensor_msgs/msg/CameraInfo    |
| drivers/arm/joint_state                     | /joint_states                     | sensor_msgs/msg/JointState    |
| drivers/tf, drivers/tf_static               | /tf, /tf_static (transient local) | tf2_msgs/msg/TFMessage        |
| robot_description (URDF)                    | /robot_description (transient local) | std_msgs/msg/String        |
| any foxglove.PointCloud (perception, map)   | /<path>                           | sensor_msgs/msg/PointCloud2   |
| any foxglove.SceneUpdate (symptoms)         | /<path>                           | visualization_msgs/msg/MarkerArray |
| any foxglove.PosesInFrame (planned views)   | /<path>                           | geometry_msgs/msg/PoseArray   |

Messages with no ROS 2 counterpart (our own pairing, detections, metrics, status...) are left out and
counted in the returned `ExportResult.skipped`. Header stamps are the messages' own timestamps (images: the
trigger); bag receive times are the recording's log times.
"""
from __future__ import annotations

import argparse
import struct
import sys
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from recorder.mcap_reader import RecordingReadError, iter_recording, recording_files
from recorder.pb_schema import decode

BAG_VERSION = 5

# foxglove.PackedElementField NumericType -> sensor_msgs/PointField datatype
_POINT_FIELD_TYPES = {1: 2, 2: 1, 3: 4, 4: 3, 5: 6, 6: 5, 7: 7, 8: 8}
_POINT_FIELD_SIZES = {1: 1, 2: 1, 3: 2, 4: 2, 5: 4, 6: 4, 7: 4, 8: 8}
# foxglove.SceneUpdate primitive list -> visualization_msgs/Marker type
_MARKER_TYPES = {"arrows": 0, "cubes": 1, "spheres": 2, "cylinders": 3, "texts": 9}

_QOS_LATCHED = ("- history: 1\n  depth: 1\n  reliability: 1\n  durability: 1\n  deadline:\n    sec: 0\n"
                "    nsec: 0\n  lifespan:\n    sec: 0\n    nsec: 0\n  liveliness: 1\n  liveliness_lease_duration:\n"
                "    sec: 0\n    nsec: 0\n  avoid_ros_namespace_conventions: false\n")
_QOS_VOLATILE = _QOS_LATCHED.replace("durability: 1", "durability: 2").replace("depth: 1", "depth: 10")


class ExportError(ValueError):
    """The bag cannot be written (names the file or directory and why)."""


@dataclass
class ExportResult:
    bag_dir: Path
    mcap_path: Path
    counts: Counter = field(default_factory=Counter)      # ROS topic -> messages written
    types: dict[str, str] = field(default_factory=dict)   # ROS topic -> ROS type
    skipped: Counter = field(default_factory=Counter)     # recorded topic -> messages without a ROS counterpart


def _time(stamp) -> dict:
    return {"sec": int(stamp.seconds), "nanosec": int(stamp.nanos)}


def _header(stamp, frame_id: str) -> dict:
    return {"stamp": _time(stamp), "frame_id": frame_id}


def _ns_time(ns: int) -> dict:
    return {"sec": int(ns // 1_000_000_000), "nanosec": int(ns % 1_000_000_000)}


def _vec(v) -> dict:
    return {"x": float(v.x), "y": float(v.y), "z": float(v.z)}


def _quat(q) -> dict:
    return {"x": float(q.x), "y": float(q.y), "z": float(q.z), "w": float(q.w)}


def _pose(p) -> dict:
    return {"position": _vec(p.position), "orientation": _quat(p.orientation)}


def image(msg) -> tuple[str, dict]:
    return "sensor_msgs/msg/Image", {
        "header": _header(msg.timestamp, msg.frame_id), "height": msg.height, "width": msg.width,
        "encoding": msg.encoding, "is_bigendian": 0, "step": msg.step, "data": bytes(msg.data)}


def compressed_image(msg) -> tuple[str, dict]:
    return "sensor_msgs/msg/CompressedImage", {
        "header": _header(msg.timestamp, msg.frame_id), "format": msg.format, "data": bytes(msg.data)}


def camera_info(msg) -> tuple[str, dict]:
    roi = {"x_offset": 0, "y_offset": 0, "height": 0, "width": 0, "do_rectify": False}
    return "sensor_msgs/msg/CameraInfo", {
        "header": _header(msg.timestamp, msg.frame_id), "height": msg.height, "width": msg.width,
        "distortion_model": msg.distortion_model, "d": list(msg.D), "k": list(msg.K), "r": list(msg.R),
        "p": list(msg.P), "binning_x": 0, "binning_y": 0, "roi": roi}


def joint_state(msg) -> tuple[str, dict]:
    names = list(msg.names) or [f"joint{i + 1}" for i in range(len(msg.position))]
    return "sensor_msgs/msg/JointState", {
        "header": {"stamp": _ns_time(msg.stamp_ns), "frame_id": ""}, "name": names,
        "position": list(msg.position), "velocity": list(msg.velocity), "effort": list(msg.effort)}


def tf_message(msg) -> tuple[str, dict]:
    return "tf2_msgs/msg/TFMessage", {"transforms": [
        {"header": _header(t.timestamp, t.parent_frame_id), "child_frame_id": t.child_frame_id,
         "transform": {"translation": _vec(t.translation), "rotation": _quat(t.rotation)}}
        for t in msg.transforms]}


def point_cloud(msg) -> tuple[str, dict]:
    """foxglove.PointCloud -> PointCloud2 (unordered, height 1). The cloud's pose must be identity: PointCloud2
    has none (ours always are: points are in frame_id)."""
    p = msg.pose
    if (p.position.x, p.position.y, p.position.z) != (0, 0, 0) or \
            (p.orientation.x, p.orientation.y, p.orientation.z) != (0, 0, 0):
        raise ExportError(f"PointCloud in {msg.frame_id!r} has a non-identity pose; PointCloud2 cannot carry it")
    n = len(msg.data) // msg.point_stride if msg.point_stride else 0
    fields = [{"name": f.name, "offset": f.offset, "datatype": _POINT_FIELD_TYPES.get(f.type, 7), "count": 1}
              for f in msg.fields]
    return "sensor_msgs/msg/PointCloud2", {
        "header": _header(msg.timestamp, msg.frame_id), "height": 1, "width": n, "fields": fields,
        "is_bigendian": False, "point_step": msg.point_stride, "row_step": msg.point_stride * n,
        "data": bytes(msg.data[: n * msg.point_stride]), "is_dense": True}


def _color(c) -> dict:
    return {"r": float(c.r), "g": float(c.g), "b": float(c.b), "a": float(c.a)}


def marker_array(msg) -> tuple[str, dict]:
    """foxglove.SceneUpdate -> MarkerArray: one Marker per primitive (cube, sphere, cylinder, arrow, text),
    namespace = entity id; a deletion of all entities -> one DELETEALL marker."""
    markers = []
    if any(d.type == 1 for d in msg.deletions):            # foxglove SceneEntityDeletion.Type.ALL
        markers.append(_marker({"stamp": {"sec": 0, "nanosec": 0}, "frame_id": ""}, "", 0, 0, 3))
    for e in msg.entities:
        header = _header(e.timestamp, e.frame_id)
        lifetime = {"sec": int(e.lifetime.seconds), "nanosec": int(e.lifetime.nanos)}
        i = 0
        for kind, mtype in _MARKER_TYPES.items():
            for prim in getattr(e, kind):
                mk = _marker(header, e.id, i, mtype, 0, lifetime, e.frame_locked)
                mk["pose"] = _pose(prim.pose)
                mk["color"] = _color(prim.color)
                if kind == "texts":
                    mk["text"] = prim.text
                    mk["scale"] = {"x": 0.0, "y": 0.0, "z": float(prim.font_size)}
                elif kind == "arrows":
                    mk["scale"] = {"x": float(prim.shaft_length + prim.head_length),
                                   "y": float(prim.shaft_diameter), "z": float(prim.head_diameter)}
                else:
                    mk["scale"] = _vec(prim.size)
                markers.append(mk)
                i += 1
    return "visualization_msgs/msg/MarkerArray", {"markers": markers}


def _marker(header: dict, ns: str, marker_id: int, mtype: int, action: int, lifetime: dict | None = None,
            frame_locked: bool = False) -> dict:
    zero = {"x": 0.0, "y": 0.0, "z": 0.0}
    return {"header": header, "ns": ns, "id": marker_id, "type": mtype, "action": action,
            "pose": {"position": dict(zero), "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}},
            "scale": dict(zero), "color": {"r": 0.0, "g": 0.0, "b": 0.0, "a": 0.0},
            "lifetime": lifetime or {"sec": 0, "nanosec": 0}, "frame_locked": frame_locked, "points": [],
            "colors": [], "texture_resource": "",
            "texture": {"header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": ""}, "format": "", "data": b""},
            "uv_coordinates": [], "text": "", "mesh_resource": "",
            "mesh_file": {"filename": "", "data": b""}, "mesh_use_embedded_materials": False}


def pose_array(msg) -> tuple[str, dict]:
    return "geometry_msgs/msg/PoseArray", {"header": _header(msg.timestamp, msg.frame_id),
                                           "poses": [_pose(p) for p in msg.poses]}


def robot_description(data: bytes) -> tuple[str, dict]:
    """The recorder's std_msgs/String CDR (recorder/robot_description.py) -> its text."""
    (n,) = struct.unpack_from("<I", data, 4)
    return "std_msgs/msg/String", {"data": data[8: 8 + n - 1].decode("utf-8")}


CONVERTERS: dict[str, Callable] = {
    "foxglove.RawImage": image, "foxglove.CompressedImage": compressed_image,
    "foxglove.CameraCalibration": camera_info, "blightscout.JointState": joint_state,
    "foxglove.FrameTransforms": tf_message, "foxglove.PointCloud": point_cloud,
    "foxglove.SceneUpdate": marker_array, "foxglove.PosesInFrame": pose_array,
}
_RENAMES = {"drivers/arm/joint_state": "/joint_states", "drivers/tf": "/tf", "drivers/tf_static": "/tf_static",
            "robot_description": "/robot_description"}
LATCHED_ROS_TOPICS = ("/tf_static", "/robot_description")


def ros_topic(topic: str, schema_name: str) -> str:
    """The ROS 2 topic of a recorded topic: `blightscout/<robot>/drivers/camera/left/image_raw` ->
    `/camera/left/image_raw`; known names as ROS tools expect them (/joint_states, /tf, /tf_static)."""
    parts = topic.split("/", 2)
    rel = parts[2] if len(parts) == 3 and parts[0] == "blightscout" else topic.lstrip("/")
    if rel in _RENAMES:
        return _RENAMES[rel]
    if rel.startswith("drivers/"):
        rel = rel[len("drivers/"):]
    elif rel.startswith("pipeline/"):
        rel = rel[len("pipeline/"):]
    name = "/" + rel
    return name + "/compressed" if schema_name == "foxglove.CompressedImage" else name


def _qos(topic: str) -> str:
    """The offered QoS profile of a ROS topic, as rosbag2 writes it (latched topics: transient local)."""
    return _QOS_LATCHED if topic in LATCHED_ROS_TOPICS else _QOS_VOLATILE


def _metadata_yaml(result: ExportResult, first: dict[str, int], last: dict[str, int]) -> str:
    start = min(first.values(), default=0)
    end = max(last.values(), default=0)
    total = sum(result.counts.values())
    lines = ["rosbag2_bagfile_information:", f"  version: {BAG_VERSION}", "  storage_identifier: mcap",
             "  duration:", f"    nanoseconds: {end - start}", "  starting_time:",
             f"    nanoseconds_since_epoch: {start}", f"  message_count: {total}", "  topics_with_message_count:"]
    for topic in sorted(result.counts):
        qos = _qos(topic)
        lines += ["    - topic_metadata:", f"        name: {topic}", f"        type: {result.types[topic]}",
                  "        serialization_format: cdr",
                  "        offered_qos_profiles: " + _yaml_block(qos, 10),
                  f"      message_count: {result.counts[topic]}"]
    lines += ["  compression_format: \"\"", "  compression_mode: \"\"", "  relative_file_paths:",
              f"    - {result.mcap_path.name}", "  files:", f"      - path: {result.mcap_path.name}",
              "        starting_time:", f"          nanoseconds_since_epoch: {start}", "        duration:",
              f"          nanoseconds: {end - start}", f"        message_count: {total}"]
    return "\n".join(lines) + "\n"


def _yaml_block(text: str, indent: int) -> str:
    """A YAML literal block scalar of `text` at `indent` spaces (rosbag2 stores QoS profiles this way)."""
    pad = " " * indent
    return "|\n" + "".join(pad + ln + "\n" for ln in text.rstrip("\n").split("\n")).rstrip("\n")


def export_ros2(recording: str | Path, out_dir: str | Path) -> ExportResult:
    """Write the rosbag2 bag of `recording` (file, split series or run directory) into `out_dir`, which must
    not exist yet or be empty. Returns what was written and what was left out."""
    from mcap_ros2.writer import Writer
    from rosbags.typesys import Stores, get_typestore

    files = recording_files(recording)       # fails before anything is created
    out = Path(out_dir)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise ExportError(f"{out}: exists and is not an empty directory (a bag is written into a new directory)")
    out.mkdir(parents=True, exist_ok=True)
    store = get_typestore(Stores.ROS2_HUMBLE)
    result = ExportResult(out, out / f"{out.name}_0.mcap")
    schemas: dict[str, object] = {}
    first: dict[str, int] = {}
    last: dict[str, int] = {}
    with open(result.mcap_path, "wb") as f:
        writer = Writer(f)
        try:
            for rec in iter_recording(files):
                if rec.topic.endswith("robot_description") and rec.schema_encoding == "ros2msg":
                    ros_type, msg = robot_description(rec.data)
                elif rec.schema_encoding == "protobuf" and rec.schema_name in CONVERTERS:
                    ros_type, msg = CONVERTERS[rec.schema_name](decode(rec.schema_name, rec.schema_data, rec.data))
                else:
                    result.skipped[rec.topic] += 1
                    continue
                topic = ros_topic(rec.topic, rec.schema_name)
                if result.types.setdefault(topic, ros_type) != ros_type:
                    raise ExportError(f"{rec.topic}: {ros_type} on {topic}, which already carries "
                                      f"{result.types[topic]}")
                schema = schemas.get(ros_type)
                if schema is None:
                    schema = schemas[ros_type] = writer.register_msgdef(ros_type,
                                                                        store.generate_msgdef(ros_type, 2)[0])
                if topic not in result.counts:
                    # rosbag2 keeps each topic's QoS in its MCAP channel metadata as well as in metadata.yaml
                    # (readers match the two); mcap-ros2-support registers channels without metadata, so the
                    # channel is registered here, on its writer, before its first message
                    writer._channel_ids[topic] = writer._writer.register_channel(
                        topic=topic, message_encoding="cdr", schema_id=schema.id,
                        metadata={"offered_qos_profiles": _qos(topic)})
                writer.write_message(topic, schema, msg, log_time=rec.log_time_ns, publish_time=rec.log_time_ns,
                                     sequence=result.counts[topic])
                result.counts[topic] += 1
                first.setdefault(topic, rec.log_time_ns)
                last[topic] = rec.log_time_ns
        finally:
            writer.finish()
    (out / "metadata.yaml").write_text(_metadata_yaml(result, first, last))
    return result


def export_main(args: argparse.Namespace) -> int:
    """`blightscout export --ros2 IN.mcap OUT_DIR`."""
    if not args.ros2:
        print("blightscout export: choose the format: --ros2 (the only one)", file=sys.stderr)
        return 2
    try:
        res = export_ros2(args.input, args.output)
    except (ExportError, RecordingReadError) as e:
        print(f"blightscout export: {e}", file=sys.stderr)
        return 2
    print(f"wrote ROS 2 bag {res.bag_dir} ({sum(res.counts.values())} messages on {len(res.counts)} topics):")
    for t in sorted(res.counts):
        print(f"  {t:40s} {res.counts[t]:>7}  {res.types[t]}")
    if res.skipped:
        print(f"left out (no ROS 2 message type): {sum(res.skipped.values())} messages on "
              f"{len(res.skipped)} topics: {', '.join(sorted(res.skipped))}")
    return 0
