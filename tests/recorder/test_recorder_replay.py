"""Over real Zenoh sessions on loopback: publish -> record -> replay -> record again, message for message equal."""
from __future__ import annotations

import time
from collections import defaultdict

import numpy as np
import pytest

from bus import shm, topics
from bus.messages import JointState, NodeStatus, RawImage, StereoCapture
from bus.node import Node
from bus.stereo import split_capture, subscribe_captures
from recorder.config import RecorderConfig
from recorder.info import recording_info
from recorder.mcap_reader import iter_recording, read_metadata
from recorder.recorder_node import RecorderNode, TopicSelector
from recorder.replay import ReplayNode, ReplayOptions, remap_key


def _wait(cond, timeout=15.0, what="condition"):
    deadline = time.time() + timeout
    while not cond():
        assert time.time() < deadline, f"timed out waiting for {what}"
        time.sleep(0.02)


def _by_topic(path):
    out = defaultdict(list)
    for m in iter_recording(path):
        out[m.topic].append((m.schema_name, m.data))
    return dict(out)


def _start_recorder(path, bus_config, **cfg):
    rec = RecorderNode(path, bus_config, RecorderConfig(min_free_disk_mb=1, **cfg), role="hub")
    t = rec.run_in_thread()
    assert rec.ready.wait(10), "recorder did not start"
    return rec, t


def _stop(node, thread):
    node.stop()
    thread.join(timeout=15)
    assert not thread.is_alive()


def _image(i: int) -> RawImage:
    frame = np.full((120, 200, 3), i, np.uint8)     # 72 kB: above bus/shm.py's threshold, as camera images are
    img = RawImage(width=200, height=120, encoding="rgb8", step=600, frame_id="left", data=frame.tobytes())
    img.timestamp.FromNanoseconds(i)
    return img


def test_record_replay_record_is_message_for_message_equal(tmp_path, bus_config):
    first, second = tmp_path / "first.mcap", tmp_path / "second.mcap"
    rec, t = _start_recorder(first, bus_config)
    src = Node("fake_drivers", bus_config)
    status = []
    try:
        js_pub = src.publisher(topics.ARM_JOINT_STATE)
        # camera topics drop under congestion when published live; this test is about the recorder, so they
        # go through reliable raw publishers (same key, same bytes, same type attachment)
        img_raw = src.raw_publisher(topics.CAMERA_LEFT_IMAGE.key("test"), "foxglove.RawImage")
        st_raw = src.raw_publisher(topics.CAMERA_STEREO.key("test"), "blightscout.StereoCapture")
        src.subscribe(topics.RECORDER_STATUS, status.append)
        # probe until the recorder's subscription is routed (probes are recorded too, and replayed)
        seq = 0
        while not rec.received:
            js_pub.put(JointState(seq=seq, stamp_ns=seq))
            seq += 1
            time.sleep(0.02)
        for i in range(60):
            js_pub.put(JointState(seq=seq + i, stamp_ns=seq + i, position=[i * 0.01] * 6))
            if i % 6 == 0:
                img_raw.put_bytes(_image(i).SerializeToString(), "foxglove.RawImage")
                st = StereoCapture(capture_id=f"c{i}", trigger_seq=i)
                st.left.CopyFrom(_image(i))
                st.right.CopyFrom(_image(i + 1))
                st_raw.put_bytes(st.SerializeToString(), "blightscout.StereoCapture")
            time.sleep(0.002)
        _wait(lambda: sum(rec.writer.stats.written.values()) >= seq + 60 + 20, what="recording of all messages")
        _wait(lambda: any(s.state == "running" for s in status), what="recorder status")
    finally:
        src.close()
        _stop(rec, t)
    original = _by_topic(first)
    assert len(original[topics.ARM_JOINT_STATE.key("test")]) == seq + 60
    assert len(original[topics.CAMERA_STEREO.key("test")]) == 10
    assert topics.RECORDER_STATUS.key("test") not in original    # its own status is not recorded
    stats = read_metadata(first)["recording_stats"]
    key = topics.ARM_JOINT_STATE.key("test")
    assert stats[f"{key}.received"] == stats[f"{key}.written"] == str(seq + 60)
    assert stats[f"{key}.dropped"] == "0"
    counters = {c.name: c.value for c in status[-1].counters}
    assert counters["dropped_total"] == 0 and counters[f"{key}.received"] > 0

    rec2, t2 = _start_recorder(second, bus_config)
    player = ReplayNode(first, bus_config, ReplayOptions(rate=4.0))
    pool = shm.pool(bus_config.shared_memory_pool_mb)
    from_shm = pool.sent + pool.fallbacks
    tp = player.run_in_thread()
    try:
        assert player.done.wait(30), "replay did not finish"
        total = sum(len(v) for v in original.values())
        assert sum(player.published.values()) == total
        # replayed images take our bus's publishing path: put from the shared-memory pool (bus/shm.py)
        assert pool.unavailable or pool.sent + pool.fallbacks - from_shm == 20
        _wait(lambda: sum(rec2.writer.stats.written.values()) >= total, what="second recording")
    finally:
        tp.join(timeout=10)
        _stop(rec2, t2)
    assert _by_topic(second) == original
    # replay at rate 4 keeps the pace: the second recording spans about a quarter of the first
    d1, d2 = recording_info(first).duration_s, recording_info(second).duration_s
    assert d2 < d1


def test_replay_time_range_filters_and_remap(tmp_path, bus_config):
    from recorder.mcap_writer import McapRecordWriter, McapWriterOptions
    from bus import codec
    path = tmp_path / "src.mcap"
    js_key, st_key = topics.ARM_JOINT_STATE.key("orig"), topics.DRIVERS_STATUS.key("orig")
    with McapRecordWriter(path, McapWriterOptions(min_free_disk_mb=1)) as w:
        for i in range(100):   # 10 ms apart: 1 s
            w.write(js_key, "blightscout.JointState", "protobuf", codec.schema_for("blightscout.JointState"),
                    JointState(seq=i).SerializeToString(), 5_000_000_000 + i * 10_000_000)
            if i % 10 == 0:
                w.write(st_key, "blightscout.NodeStatus", "protobuf", codec.schema_for("blightscout.NodeStatus"),
                        NodeStatus(node="drivers", message=str(i)).SerializeToString(),
                        5_000_000_000 + i * 10_000_000)
    got = []
    with Node("listener", bus_config, role="hub") as listener:
        listener.subscribe_raw("blightscout/test/**", lambda k, p, tn, s: got.append((k, tn, p)))
        opts = ReplayOptions(rate=0, start_s=0.2, end_s=0.5, robot="test", exclude=["drivers/status"],
                             remap=["blightscout/test/drivers/arm=blightscout/test/replayed/arm"])
        player = ReplayNode(path, bus_config, opts)
        tp = player.run_in_thread()
        assert player.done.wait(20)
        tp.join(timeout=10)
        _wait(lambda: len(got) >= 30, what="replayed joint states")
        time.sleep(0.2)
    assert len(got) == 30
    assert {k for k, _, _ in got} == {"blightscout/test/replayed/arm/joint_state"}
    assert [JointState.FromString(p).seq for _, _, p in got] == list(range(20, 50))
    assert {tn for _, tn, _ in got} == {"blightscout.JointState"}


def test_selector_and_remap_rules():
    sel = TopicSelector("r", include=["drivers/*"], exclude=["drivers/camera/*"])
    assert sel("blightscout/r/drivers/arm/joint_state")
    assert not sel("blightscout/r/drivers/camera/stereo")
    assert not sel("blightscout/r/pipeline/map/summary")
    o = ReplayOptions(remap=["blightscout/a/drivers=blightscout/a/old_drivers"])
    assert remap_key("blightscout/a/drivers/arm/joint_state", o) == "blightscout/a/old_drivers/arm/joint_state"
    assert remap_key("blightscout/a/driversX/y", o) == "blightscout/a/driversX/y"
    with pytest.raises(ValueError, match="remap"):
        ReplayOptions(remap=["nope"])
    with pytest.raises(ValueError, match="rate"):
        ReplayOptions(rate=-1)


@pytest.mark.parametrize("layout", ["split", "legacy"])
def test_replay_answers_capture_and_goal_queries_like_the_drivers_node(tmp_path, bus_config, layout):
    from bus import codec
    from bus.messages import ArmGoal, CaptureRequest
    from bus.node import BusTimeout
    from recorder.mcap_writer import McapRecordWriter, McapWriterOptions
    path = tmp_path / "inspection.mcap"
    with McapRecordWriter(path, McapWriterOptions(min_free_disk_mb=1)) as w:
        for i in range(3):
            st = StereoCapture(capture_id=f"c{i}", trigger_seq=10 + i, trigger_stamp_ns=500 + i,
                               joint_state=JointState(position=[i] * 6))
            st.left.CopyFrom(_image(i))
            st.right.CopyFrom(_image(i + 100))
            st.right.frame_id = "right"
            parts = [(topics.CAMERA_STEREO, st)] if layout == "legacy" else list(zip(
                (topics.CAMERA_LEFT_IMAGE, topics.CAMERA_RIGHT_IMAGE, topics.CAMERA_STEREO), split_capture(st)[1:]
                + split_capture(st)[:1]))
            for t, msg in parts:
                name = codec.type_name(msg)
                w.write(t.key("rec"), name, "protobuf", codec.schema_for(name), msg.SerializeToString(), 1000 + i)
            w.write(topics.ARM_JOINT_STATE.key("rec"), "blightscout.JointState", "protobuf",
                    codec.schema_for("blightscout.JointState"), JointState(seq=i).SerializeToString(), 1000 + i)
    got = []
    player = ReplayNode(path, bus_config, ReplayOptions(rate=0, robot="test", answer_queries=True,
                                                        wait_for_subscribers_s=0), role="hub")
    tp = player.run_in_thread()
    client = Node("pipeline", bus_config)
    try:
        subscribe_captures(client, got.append)
        deadline = time.time() + 15
        while True:
            try:
                res = client.request(topics.ARM_GOAL, ArmGoal(goal_id="g0"), timeout_s=1.0)
                break
            except BusTimeout:
                assert time.time() < deadline, "replay never answered arm/goal"
        assert res.ok and res.goal_id == "g0" and list(res.final_state.position) == [0] * 6
        time.sleep(0.3)
        # One capture at a time, as the pipeline asks: the image topics keep only the newest message, so
        # captures requested back to back may legitimately replace each other's images before the subscriber
        # has read them (the batch version timed out once in a full suite run; not reproduced alone or loaded).
        replies = []
        for i in range(4):
            replies.append(client.request(topics.CAMERA_CAPTURE, CaptureRequest(request_id=f"r{i}"), timeout_s=5))
            if i < 3:
                _wait(lambda: len(got) == i + 1, what=f"replayed capture c{i}")
        assert [r.capture_id for r in replies[:3]] == ["c0", "c1", "c2"] and all(r.ok for r in replies[:3])
        assert not replies[3].ok and "all 3 recorded captures" in replies[3].message
        assert [c.capture_id for c in got] == ["c0", "c1", "c2"] and got[1].left.data == _image(1).data
        assert got[2].right.data == _image(102).data
        assert player.done.is_set() and tp.is_alive()        # timed stream over, still serving
    finally:
        client.close()
        player.stop()
        tp.join(timeout=10)
