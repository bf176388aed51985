"""ReplayImageSource serves a recording's stereo captures as an ImageSource (raw and JPEG-recorded)."""
from __future__ import annotations

import numpy as np
import pytest

from bus import codec, topics
from bus.messages import JointState, RawImage, StereoCapture
from bus.stereo import split_capture
from mocks.replay_source import ReplayImageSource, ReplaySourceError
from recorder.mcap_writer import McapRecordWriter, McapWriterOptions


def _capture(i: int) -> StereoCapture:
    left = np.full((48, 64, 3), 10 * i, np.uint8)
    left[:, :, 2] = 200
    cap = StereoCapture(capture_id=f"cap{i}", trigger_seq=100 + i, simulated=True,
                        joint_state=JointState(position=[0.1 * i] * 6))
    cap.left.CopyFrom(RawImage(width=64, height=48, encoding="rgb8", step=192, data=left.tobytes()))
    cap.right.CopyFrom(RawImage(width=64, height=48, encoding="rgb8", step=192, data=(left // 2).tobytes()))
    cap.sim_truth.width, cap.sim_truth.height = 64, 48
    cap.sim_truth.instance_ids = np.full(64 * 48, i, "<i4").tobytes()
    cap.sim_truth.instance_class[i] = 1
    return cap


def _record(path, jpeg_quality=0, n=4, layout="split"):
    """A recording of n captures: "split" as the drivers publish them (per-camera images + pairing), or
    "legacy" (one StereoCapture with the pixels inline, as recordings before the per-camera channels)."""
    with McapRecordWriter(path, McapWriterOptions(min_free_disk_mb=1, jpeg_quality=jpeg_quality)) as w:
        for i in range(n):
            cap = _capture(i)
            cap.trigger_stamp_ns = 5_000 + i
            parts = [(topics.CAMERA_STEREO, cap)] if layout == "legacy" else list(zip(
                (topics.CAMERA_STEREO, topics.CAMERA_LEFT_IMAGE, topics.CAMERA_RIGHT_IMAGE), split_capture(cap)))
            for t, msg in reversed(parts):   # images first, as published
                name = codec.type_name(msg)
                w.write(t.key("sim"), name, "protobuf", codec.schema_for(name), msg.SerializeToString(), 1_000 + i)
            w.write(topics.ARM_JOINT_STATE.key("sim"), "blightscout.JointState", "protobuf",
                    codec.schema_for("blightscout.JointState"), JointState(seq=i).SerializeToString(), 1_000 + i)


@pytest.mark.parametrize("layout", ["split", "legacy"])
def test_sequence_mode_serves_recorded_pairs_in_order_and_loops(tmp_path, layout):
    _record(tmp_path / "r.mcap", layout=layout)
    src = ReplayImageSource(tmp_path / "r.mcap")
    assert len(src) == 4 and "replay" in src.name
    frames = [src.render(seq, None) for seq in range(5)]
    assert [f.extras["recorded_capture_id"] for f in frames] == ["cap0", "cap1", "cap2", "cap3", "cap0"]
    f1 = frames[1]
    expected = np.full((48, 64, 3), 10, np.uint8)
    expected[:, :, 2] = 200
    np.testing.assert_array_equal(f1.left, expected)
    np.testing.assert_array_equal(f1.right, expected // 2)
    assert f1.extras["replayed"] and f1.extras["simulated"] and f1.extras["instance_classes"] == {1: 1}
    assert f1.extras["instance_ids"].shape == (48, 64) and (f1.extras["instance_ids"] == 1).all()


@pytest.mark.parametrize("layout", ["split", "legacy"])
def test_nearest_joint_mode_and_jpeg_recordings(tmp_path, layout):
    _record(tmp_path / "j.mcap", jpeg_quality=95, layout=layout)
    src = ReplayImageSource(tmp_path / "j.mcap", mode="nearest_joint", loop=False)
    f = src.render(7, JointState(position=[0.21] * 6))
    assert f.extras["recorded_capture_id"] == "cap2" and f.left.shape == (48, 64, 3)
    assert abs(int(f.left[10, 10, 2]) - 200) < 8          # JPEG-recorded, decoded back to RGB


def test_errors_name_the_file(tmp_path):
    with pytest.raises(ReplaySourceError, match="no such recording"):
        ReplayImageSource(tmp_path / "missing.mcap")
    path = tmp_path / "nojs.mcap"
    with McapRecordWriter(path, McapWriterOptions(min_free_disk_mb=1)) as w:
        w.write("x", "blightscout.JointState", "protobuf", codec.schema_for("blightscout.JointState"), b"", 1)
    with pytest.raises(ReplaySourceError, match="holds no blightscout.StereoCapture"):
        ReplayImageSource(path)
    _record(tmp_path / "one.mcap", n=1)
    src = ReplayImageSource(tmp_path / "one.mcap", loop=False)
    src.render(0)
    with pytest.raises(ReplaySourceError, match="loop=False"):
        src.render(1)


def test_fake_cameras_on_the_real_trigger_path_deliver_the_recorded_pairs(tmp_path):
    from drivers.stereo_pairing import PairingOptions
    from drivers.trigger_board import SerialTriggerBoard, TriggerBoardConfig
    from mocks.fake_cameras import FakeStereoCamera, ImageSource
    from mocks.fake_trigger_board import FakeTriggerBoard

    _record(tmp_path / "r.mcap")
    src = ReplayImageSource(tmp_path / "r.mcap")
    assert isinstance(src, ImageSource)
    ms = 1_000_000
    pairing = PairingOptions(max_skew_ns=2 * ms, trigger_early_ns=10 * ms, trigger_late_ns=100 * ms,
                             max_wait_ns=150 * ms)
    with FakeTriggerBoard(rate_hz=1) as fake:
        cfg = TriggerBoardConfig(port=fake.port, timeout_s=0.5, open_settle_s=0.0, value_delay_s=0.01)
        with SerialTriggerBoard(cfg) as board, FakeStereoCamera(fake, src, pairing=pairing) as cam:
            cam.start(triggered=True)
            got = []
            for _ in range(2):
                ev = board.trigger()
                cam.expect_trigger(ev.seq, ev.stamp_ns)
                pair = cam.grab(0.5)
                assert pair is not None
                got.append(pair)
    assert "replay" in cam.source
    np.testing.assert_array_equal(got[1].left.image[..., 2], 200)
    assert int(got[1].left.image[0, 0, 0]) == 10            # the 2nd recorded capture
