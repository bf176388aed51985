"""Viewer: a recording with every drawn message type -> .rrd that Rerun's own reader opens (headless, file sink)."""
from __future__ import annotations

import numpy as np
import pytest

from bus import codec, topics
from bus.messages import (Candidate, CameraCalibration, ClassMetrics, Detection, Detections, FrameTransforms,
                          JointState, Log, MapSummary, Metrics, PackedElementField, PhaseTiming, PointCloud,
                          RawImage, StereoCapture, SymptomCluster, ViewpointPlan, VoxelList)
from bus.stereo import split_capture
from recorder.mcap_writer import McapRecordWriter, McapWriterOptions
from recorder.urdf_chain import parse_urdf
from recorder.viewer import (BlightscoutViewer, class_colors, mat_to_quat_xyzw, mcap_to_rrd, point_cloud_fields,
                             quat_to_mat, rerun_mcap_convert)

ROBOT = "test"
Q = [0.1, -0.6, -0.7, 0.2, 0.9, 1.4]
NAMES = [f"joint{i}" for i in range(1, 7)]


def _urdf() -> str:
    from robot_model.urdf import build_urdf
    return build_urdf()


def _image(w=96, h=72, value=100) -> RawImage:
    a = np.full((h, w, 3), value, np.uint8)
    a[:, : w // 2, 0] = 250
    return RawImage(width=w, height=h, encoding="rgb8", step=w * 3, data=a.tobytes(),
                    frame_id="camera_left_optical_frame")


def _cloud() -> PointCloud:
    pts = np.zeros(50, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("class_id", "<i4"), ("confidence", "<f4")])
    pts["x"] = np.linspace(0, 1, 50)
    pts["class_id"] = np.arange(50) % 2
    pts["confidence"] = 0.7
    fields = [PackedElementField(name=n, offset=o, type=t) for n, o, t in
              [("x", 0, 7), ("y", 4, 7), ("z", 8, 7), ("class_id", 12, 6), ("confidence", 16, 7)]]
    return PointCloud(frame_id="map", point_stride=20, fields=fields, data=pts.tobytes())


def _messages():
    """(topic, message) pairs covering every type the viewer draws."""
    stereo = StereoCapture(capture_id="c0", trigger_seq=1, trigger_stamp_ns=999,
                           joint_state=JointState(names=NAMES, position=Q))
    stereo.left.CopyFrom(_image())
    stereo.right.CopyFrom(_image(value=50))
    stereo.right.frame_id = "camera_right_optical_frame"
    stereo.sim_truth.width, stereo.sim_truth.height = 96, 72
    stereo.sim_truth.depth = np.full(96 * 72, 0.8, "<f4").tobytes()
    cal = CameraCalibration(frame_id="camera_left_optical_frame", width=96, height=72,
                            K=[80, 0, 48, 0, 80, 36, 0, 0, 1])
    det = Detections(capture_id="c0", image_width=48, image_height=36, detections=[
        Detection(class_id=1, class_name="canker", score=0.9, x1=5, y1=5, x2=20, y2=15, mask_width=3,
                  mask_height=2, mask=bytes([0, 1, 1, 1, 1, 0]))])
    centers = np.array([[0.0, 1.0, 1.0], [0.02, 1.0, 1.0], [0.04, 1.0, 1.0]], "<f4")
    vox = VoxelList(resolution_m=0.02, centers=centers.tobytes(), class_ids=np.array([0, 1, -1], np.int8).tobytes(),
                    confidences=np.array([0.9, 0.5, 0.2], "<f4").tobytes())
    summary = MapSummary(viewpoint=1, resolution_m=0.02, coverage=0.4,
                         clusters=[SymptomCluster(class_id=1, voxel_count=12, mean_confidence=0.8)])
    summary.roi_min.x, summary.roi_max.x, summary.roi_max.y, summary.roi_max.z = -0.5, 0.5, 1.5, 2.0
    plan = ViewpointPlan(viewpoint=1, planner="semantic", gain=3.0, planning_time_s=0.4,
                         candidates=[Candidate(utility=1.0, feasible=True), Candidate(utility=0.5, feasible=False)])
    plan.pose.position.x, plan.pose.orientation.w = 0.3, 1.0
    for c in plan.candidates:
        c.pose.orientation.w = 1.0
    metrics = Metrics(viewpoint=1, coverage_percent=40.0, mean_f1=0.5,
                      classes=[ClassMetrics(class_id=0, f1=0.4), ClassMetrics(class_id=1, f1=0.6)],
                      timings=[PhaseTiming(phase="perception", seconds=0.2)])
    tf = FrameTransforms()
    t = tf.transforms.add()
    t.parent_frame_id, t.child_frame_id = "base_footprint", "link_base"
    t.rotation.w = 1.0
    pairing, left, right = split_capture(stereo)      # as the drivers publish a capture
    return [(topics.CAMERA_LEFT_INFO, cal), (topics.TF, tf),
            (topics.ARM_JOINT_STATE, JointState(names=NAMES, position=Q)),
            (topics.CAMERA_LEFT_IMAGE, left), (topics.CAMERA_RIGHT_IMAGE, right), (topics.CAMERA_STEREO, pairing),
            (topics.PERCEPTION_DETECTIONS, det), (topics.PERCEPTION_CLOUD, _cloud()),
            (topics.MAP_VOXELS, vox), (topics.MAP_SUMMARY, summary), (topics.PLAN_VIEWPOINT, plan),
            (topics.EVAL_METRICS, metrics), (topics.LOG, Log(level=2, message="viewpoint 1 done", name="pipeline"))]


@pytest.fixture
def recording(tmp_path):
    path = tmp_path / "run.mcap"
    with McapRecordWriter(path, McapWriterOptions(min_free_disk_mb=1),
                          attachments={"robot.urdf": ("application/xml", _urdf().encode())}) as w:
        for i, (topic, msg) in enumerate(_messages()):
            name = codec.type_name(msg)
            w.write(topic.key(ROBOT), name, "protobuf", codec.schema_for(name), msg.SerializeToString(),
                    1_000_000_000 + i * 1_000_000)
    return path


def test_mcap_to_rrd_has_the_expected_entities(recording, tmp_path):
    from rerun.chunk import RrdReader
    rrd = tmp_path / "run.rrd"
    counts = mcap_to_rrd(recording, rrd)        # URDF taken from the recording's attachment
    assert counts["blightscout.StereoCapture"] == 1 and counts["foxglove.PointCloud"] == 1
    summary = RrdReader(str(rrd)).store().summary()
    for entity, archetype in [
            ("/world/robot/camera/left", "Pinhole"), ("/world/robot/camera/left", "Transform3D"),
            ("/world/robot/camera/left/image", "EncodedImage"), ("/world/robot/camera/right/image", "EncodedImage"),
            ("/world/robot/camera/left/depth", "DepthImage"), ("/world/robot/camera/left/image/detections", "Boxes2D"),
            ("/world/robot/camera/left/image/masks", "SegmentationImage"),
            ("/world/robot/arm/link6", "Transform3D"), ("/world/robot/arm/link3/visual_0", "Cylinders3D"),
            ("/world/map/voxels", "Boxes3D"), ("/world/map/clusters", "Points3D"),
            ("/world/plan/candidates", "Arrows3D"), ("/world/plan/chosen", "Arrows3D"),
            ("/world/perception/cloud", "Points3D"), ("/metrics/f1/canker", "Scalars"),
            ("/metrics/coverage_percent", "Scalars"), ("/timing/perception_s", "Scalars"), ("/log", "TextLog")]:
        lines = [ln for ln in summary.splitlines() if ln.split(" ")[0] == entity]
        assert lines and any(f"{archetype}:" in ln for ln in lines), f"{entity} has no {archetype}:\n{summary}"
    assert "viewpoint" in summary


def test_rerun_own_mcap_loader_reads_our_recording(recording, tmp_path):
    from rerun.chunk import RrdReader
    out = tmp_path / "rerun_loader.rrd"
    rerun_mcap_convert(recording, out)
    summary = RrdReader(str(out)).store().summary()
    # Rerun decodes the foxglove.RawImage channel semantically into an Image
    def cols(topic):
        return " ".join(ln for ln in summary.splitlines() if ln.split(" ")[0] == "/" + topic.key(ROBOT))

    assert "'Image:buffer'" in cols(topics.CAMERA_LEFT_IMAGE), summary           # foxglove.RawImage -> Image
    assert "'Transform3D:child_frame'" in cols(topics.TF)                         # FrameTransforms -> Transform3D
    assert "'Image:buffer'" in cols(topics.CAMERA_RIGHT_IMAGE)
    assert "'CoordinateFrame:frame'" in cols(topics.CAMERA_LEFT_IMAGE)           # the image sits in its frame id
    assert "'Pinhole:image_from_camera'" in cols(topics.CAMERA_LEFT_INFO)        # CameraCalibration -> Pinhole
    assert "'Points3D:positions'" in cols(topics.PERCEPTION_CLOUD)
    assert "'blightscout.StereoCapture:message'" in cols(topics.CAMERA_STEREO)  # our own schema, decoded


def test_urdf_chain_matches_robot_model_fk():
    from robot_model.kinematics import RobotModel
    chain = parse_urdf(_urdf())
    poses = chain.link_poses(dict(zip(NAMES, Q)))
    np.testing.assert_allclose(poses["camera_left_optical_frame"], RobotModel().fk_camera(np.array(Q)), atol=1e-9)
    assert chain.movable_joints == NAMES


def test_helpers():
    R = quat_to_mat(*mat_to_quat_xyzw(np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]])))
    np.testing.assert_allclose(R, [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)
    c = class_colors(np.array([1, 1, 0]), np.array([1.0, 0.0, 1.0]))
    assert tuple(c[0]) == (220, 20, 60) and c[1, 0] < c[0, 0] and tuple(c[2]) == (255, 140, 0)
    f = point_cloud_fields(_cloud())
    assert f["x"][-1] == pytest.approx(1.0) and list(f["class_id"][:3]) == [0, 1, 0]


def test_live_viewer_logs_bus_messages_into_a_file(tmp_path, bus_config):
    import threading
    import time
    from bus.node import Node
    from recorder.viewer import new_recording, view_live
    rec = new_recording()
    rec.save(str(tmp_path / "live.rrd"))
    viewer = BlightscoutViewer(rec, _urdf())
    stop = threading.Event()
    result = {}
    th = threading.Thread(target=lambda: result.update(view_live(viewer, bus_config, stop_event=stop)))
    with Node("pub", bus_config, role="hub") as pub_node:
        pub = pub_node.publisher(topics.ARM_JOINT_STATE)
        th.start()
        deadline = time.time() + 15
        while viewer.logged["blightscout.JointState"] < 3 and time.time() < deadline:
            pub.put(JointState(names=NAMES, position=Q))
            time.sleep(0.05)
        stop.set()
        th.join(timeout=10)
    rec.flush()
    rec.disconnect()
    assert result["blightscout.JointState"] >= 3
    from rerun.chunk import RrdReader
    assert "/world/robot/arm/link6" in RrdReader(str(tmp_path / "live.rrd")).store().summary()


def test_right_camera_is_placed_by_the_recorded_stereo_extrinsics():
    from recorder.viewer import new_recording
    rec = new_recording()
    rec.memory_recording()
    viewer = BlightscoutViewer(rec, _urdf())
    tf = FrameTransforms()
    t = tf.transforms.add(parent_frame_id="camera_left_optical_frame", child_frame_id="camera_right_optical_frame")
    t.translation.x, t.translation.y, t.rotation.w = 0.0604, 0.001, 1.0
    viewer.log_tf(tf)
    js = JointState(names=NAMES, position=Q)
    T_left = viewer._camera_pose("camera_left_optical_frame", js)
    T_right = viewer._camera_pose("camera_right_optical_frame", js)
    np.testing.assert_allclose(np.linalg.inv(T_left) @ T_right[:, 3], [0.0604, 0.001, 0, 1], atol=1e-9)
    rec.disconnect()
