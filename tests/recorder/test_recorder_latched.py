"""Latched state: a recorder started after the calibration was published still records it (it asks the latched
publisher), every split file starts with the latest calibration, static transforms and robot description."""
from __future__ import annotations

import time

from bus import topics
from bus.latched import fetch_latched, latched_publisher
from bus.messages import CameraCalibration, JointState
from bus.node import Node
from recorder.config import RecorderConfig
from recorder.mcap_reader import iter_recording, recording_files
from recorder.recorder_node import RecorderNode
from recorder.robot_description import robot_description_key
from robot_model.urdf import build_urdf


def _wait(cond, timeout=15.0, what="condition"):
    deadline = time.time() + timeout
    while not cond():
        assert time.time() < deadline, f"timed out waiting for {what}"
        time.sleep(0.02)


def test_late_recorder_gets_latched_state_and_every_split_file_has_it(tmp_path, bus_config):
    drivers = Node("drivers", bus_config, role="hub")
    try:
        cal_pub = latched_publisher(drivers, topics.CAMERA_LEFT_INFO)
        js_pub = drivers.publisher(topics.ARM_JOINT_STATE)
        cal_pub.put(CameraCalibration(frame_id="camera_left_optical_frame", width=64, height=48, K=[50.0] * 9))
        # a query answered by the publisher: what a late joiner gets
        with Node("probe", bus_config) as probe:
            _wait(lambda: any(k.endswith("camera/left/camera_info") for k, _, _ in
                              fetch_latched(probe.session, bus_config.robot)), what="latched reply")
        out = tmp_path / "rec.mcap"
        rec = RecorderNode(out, bus_config, RecorderConfig(min_free_disk_mb=1, split_size_mb=0.03),
                           attachments={"robot.urdf": ("application/xml", build_urdf().encode())})
        th = rec.run_in_thread()
        assert rec.ready.wait(10)
        for i in range(400):                      # 400 x ~130 B after the URDF: several 30 kB files
            js_pub.put(JointState(seq=i, position=[0.01 * i] * 6, names=[f"joint{k}" for k in range(1, 7)]))
            time.sleep(0.002)
        time.sleep(0.5)
        rec.stop()
        th.join(timeout=15)
    finally:
        drivers.close()
    files = recording_files(out)
    assert len(files) >= 3, files
    cal_key = topics.CAMERA_LEFT_INFO.key(bus_config.robot)
    for f in files:
        msgs = list(iter_recording([f]))
        by_topic = {m.topic for m in msgs}
        assert cal_key in by_topic, f"{f.name} has no calibration"
        assert robot_description_key(bus_config.robot) in by_topic, f"{f.name} has no robot description"
        cal = next(m for m in msgs if m.topic == cal_key)
        assert cal.schema_name == "foxglove.CameraCalibration"
        assert CameraCalibration.FromString(cal.data).K[0] == 50.0
        rd = next(m for m in msgs if m.topic == robot_description_key(bus_config.robot))
        assert (rd.schema_encoding, rd.message_encoding) == ("ros2msg", "cdr") and b"<robot" in rd.data


def test_replay_leaves_the_recorders_robot_description_to_the_next_recorder():
    from recorder.replay import ReplayOptions, _selected
    assert not _selected(robot_description_key("sim"), ReplayOptions())      # the recorder writes it itself
    assert _selected(topics.TF_STATIC.key("sim"), ReplayOptions())
