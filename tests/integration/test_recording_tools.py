"""A recording of `blightscout inspect` opened with other people's tools only: Rerun's own MCAP loader shows
both camera images with their calibration (pinholes) and the tf tree; every message decodes from the schema
embedded in the file (mcap-protobuf-support, mcap-ros2-support); the ROS 2 export reads back with rosbags."""
from __future__ import annotations

from collections import Counter

import numpy as np
import pytest
from mcap.reader import make_reader

from blightscout.app import run_inspection
from blightscout.config import load_config
from blightscout.config_loader import merge
from tests.integration.conftest import SMALL_WORKSPACE

ROBOT = "sim"


@pytest.fixture(scope="module")
def inspection(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("inspect")
    cfg = load_config(None, merge(SMALL_WORKSPACE, {"run": {"viewpoints": 3}, "sim": {"tree": 3},
                                                    "drivers": {"arm": "simulated"}}))
    r = run_inspection(cfg, run_dir, progress=False, on_fault=None)
    assert r.state == "completed" and r.views == 3
    return run_dir / "recording.mcap"


def _count(path, rel: str) -> int:
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    return sum(n for cid, n in summary.statistics.channel_message_counts.items()
               if summary.channels[cid].topic == f"blightscout/{ROBOT}/{rel}")


def _key(rel: str) -> str:
    return f"/blightscout/{ROBOT}/{rel}"


@pytest.mark.slow
def test_rerun_loader_shows_both_cameras_with_calibration_and_the_tf_tree(inspection, tmp_path):
    from rerun.chunk import RrdReader

    from recorder.viewer import rerun_mcap_convert
    out = tmp_path / "rerun.rrd"
    rerun_mcap_convert(inspection, out)
    lines = RrdReader(str(out)).store().summary().splitlines()

    def cols(entity: str) -> str:
        return " ".join(ln for ln in lines if ln.split(" ")[0] == entity)

    for side in ("left", "right"):
        img = cols(_key(f"drivers/camera/{side}/image_raw"))
        assert "'Image:buffer'" in img and "'CoordinateFrame:frame'" in img, f"{side}: {img}"
        rows = sum(int(ln.split(" rows=")[1].split(" ")[0]) for ln in lines
                   if ln.startswith(_key(f"drivers/camera/{side}/image_raw") + " ") and "Image:buffer" in ln)
        assert rows == _count(inspection, "drivers/camera/stereo") >= 3   # one image per capture
        assert "'Pinhole:image_from_camera'" in cols(_key(f"drivers/camera/{side}/camera_info"))
    assert "'Transform3D:child_frame'" in cols(_key("drivers/tf"))
    assert "'Transform3D:child_frame'" in cols(_key("drivers/tf_static"))
    assert "'Points3D:colors'" in cols(_key("pipeline/map/cloud"))         # the map, symptoms in class colours
    assert "'InstancePoses3D:translations'" in cols(_key("pipeline/planning/views"))   # the chosen views
    assert "'Points3D:positions'" in cols(_key("pipeline/perception/cloud"))
    # the arm from the robot_description channel (Rerun's URDF importer), placed by the tf tree
    assert any("/visual_geometries/link3/" in ln for ln in lines)
    # each image lies in its pinhole's image plane, and the pinhole hangs in the camera's tf frame
    values = _columns(out)
    for side in ("left", "right"):
        frame = f"camera_{side}_optical_frame"
        image_frames = values[(_key(f"drivers/camera/{side}/image_raw"), "CoordinateFrame:frame")]
        info = _key(f"drivers/camera/{side}/camera_info")
        assert set(image_frames) == set(values[(info, "Pinhole:child_frame")]) == {frame + "_image_plane"}
        assert set(values[(info, "Pinhole:parent_frame")]) == {frame}
    static_children = set(values[(_key("drivers/tf_static"), "Transform3D:child_frame")])
    assert {"camera_left_optical_frame", "camera_right_optical_frame", "link_base"} <= static_children


def _columns(rrd) -> dict[tuple[str, str], list]:
    """(entity path, frame column) -> every frame name logged (flattened), read back with Rerun's chunk reader."""
    from rerun.chunk import RrdReader
    out: dict[tuple[str, str], list] = {}
    for chunk in RrdReader(str(rrd)).store().stream():
        batch = chunk.to_record_batch()
        for col in batch.schema.names:
            if col.endswith(("_frame", ":frame")):          # frame names only (time columns need pandas)
                vals = batch.column(col).to_pylist()
                out.setdefault((str(chunk.entity_path), col), []).extend(
                    v for row in vals if row is not None for v in (row if isinstance(row, list) else [row]))
    return out


@pytest.mark.slow
def test_every_message_decodes_with_the_schema_embedded_in_the_file(inspection):
    from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoders
    from mcap_ros2.decoder import DecoderFactory as Ros2Decoders

    counts: Counter = Counter()
    with open(inspection, "rb") as f:
        reader = make_reader(f, decoder_factories=[ProtobufDecoders(), Ros2Decoders()])
        summary = reader.get_summary()
        expected = sum(summary.statistics.channel_message_counts.values())
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            counts[schema.name] += 1
            if schema.name == "foxglove.RawImage":
                assert len(decoded.data) == decoded.height * decoded.step and decoded.timestamp.seconds > 0
            elif schema.name == "blightscout.StereoCapture":
                assert not decoded.left.data and decoded.left_frame_id == "camera_left_optical_frame"
            elif schema.name == "std_msgs/msg/String":
                assert decoded.data.startswith("<?xml") and "<robot" in decoded.data
    assert sum(counts.values()) == expected
    for name in ("foxglove.RawImage", "foxglove.CameraCalibration", "foxglove.FrameTransforms",
                 "foxglove.PointCloud", "foxglove.SceneUpdate", "foxglove.PosesInFrame", "blightscout.JointState",
                 "blightscout.StereoCapture", "std_msgs/msg/String"):
        assert counts[name] > 0, f"no {name} in the recording: {dict(counts)}"
    # every capture (3 views; a re-requested capture under load adds one) has both images
    assert counts["foxglove.RawImage"] == 2 * counts["blightscout.StereoCapture"] >= 6


@pytest.mark.slow
def test_ros2_export_of_an_inspection_reads_back_with_rosbags(inspection, tmp_path):
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    from bus.convert import msg_to_image
    from bus.messages import RawImage
    from recorder.mcap_reader import iter_recording
    from recorder.ros2_export import export_ros2

    res = export_ros2(inspection, tmp_path / "bag")
    recorded = Counter(m.topic for m in iter_recording(inspection))
    left = next(RawImage.FromString(m.data) for m in iter_recording(inspection)
                if m.topic.endswith("camera/left/image_raw"))
    store = get_typestore(Stores.ROS2_HUMBLE)
    with Reader(tmp_path / "bag") as reader:
        by_topic = {c.topic: c for c in reader.connections}
        assert by_topic["/camera/left/image_raw"].msgtype == "sensor_msgs/msg/Image"
        assert by_topic["/camera/right/camera_info"].msgtype == "sensor_msgs/msg/CameraInfo"
        assert by_topic["/joint_states"].msgcount == recorded[f"blightscout/{ROBOT}/drivers/arm/joint_state"]
        assert by_topic["/tf"].msgcount == recorded[f"blightscout/{ROBOT}/drivers/tf"]
        assert by_topic["/map/symptoms"].msgtype == "visualization_msgs/msg/MarkerArray"
        assert by_topic["/map/cloud"].msgtype == "sensor_msgs/msg/PointCloud2"
        assert by_topic["/planning/views"].msgtype == "geometry_msgs/msg/PoseArray"
        assert by_topic["/tf_static"].msgcount >= 1 and by_topic["/robot_description"].msgcount >= 1
        assert reader.message_count == sum(res.counts.values())
        conn = by_topic["/camera/left/image_raw"]
        first = next(store.deserialize_cdr(raw, conn.msgtype) for _, _, raw in reader.messages([conn]))
    assert (first.width, first.height, first.encoding) == (left.width, left.height, "rgb8")
    np.testing.assert_array_equal(np.asarray(first.data).reshape(first.height, first.width, 3), msg_to_image(left))
