"""Captures read back from recordings: split (per-camera images + pairing), JPEG-re-encoded, and legacy
(pixels inside StereoCapture) recordings all give the same complete captures; calibration reads them."""
from __future__ import annotations

import numpy as np
import pytest

from bus import codec, topics
from bus import messages as m
from bus.convert import image_to_msg, joint_state_msg, msg_to_image
from bus.stereo import split_capture
from recorder.captures import capture_images, recorded_captures
from recorder.mcap_reader import iter_recording
from recorder.mcap_writer import McapRecordWriter, McapWriterOptions


def _capture(i: int) -> m.StereoCapture:
    rng = np.random.default_rng(i)
    cap = m.StereoCapture(capture_id=f"c{i}", trigger_seq=i, trigger_stamp_ns=(i + 1) * 10**9, simulated=True)
    cap.left.CopyFrom(image_to_msg(rng.integers(0, 255, (24, 32, 3), dtype=np.uint8), 0, "camera_left_optical_frame"))
    cap.right.CopyFrom(image_to_msg(rng.integers(0, 255, (24, 32, 3), dtype=np.uint8), 0,
                                    "camera_right_optical_frame"))
    cap.joint_state.CopyFrom(joint_state_msg(np.full(6, 0.1 * i), cap.trigger_stamp_ns))
    return cap


def _write(path, layout: str, jpeg_quality: int = 0, n: int = 3):
    with McapRecordWriter(path, McapWriterOptions(min_free_disk_mb=1, jpeg_quality=jpeg_quality)) as w:
        for i in range(n):
            cap = _capture(i)
            pairing, left, right = split_capture(cap)
            parts = [(topics.CAMERA_STEREO, cap)] if layout == "legacy" else [
                (topics.CAMERA_LEFT_IMAGE, left), (topics.CAMERA_RIGHT_IMAGE, right), (topics.CAMERA_STEREO, pairing)]
            for k, (t, msg) in enumerate(parts):
                name = codec.type_name(msg)
                w.write(t.key("sim"), name, "protobuf", codec.schema_for(name), msg.SerializeToString(),
                        cap.trigger_stamp_ns + k)


@pytest.mark.parametrize("layout", ["split", "legacy"])
def test_recorded_captures_are_complete_in_every_layout(tmp_path, layout):
    _write(tmp_path / "r.mcap", layout)
    caps = list(recorded_captures(iter_recording(tmp_path / "r.mcap")))
    assert [c.capture_id for c in caps] == ["c0", "c1", "c2"]
    for c in caps:
        ref = _capture(c.trigger_seq)
        np.testing.assert_array_equal(msg_to_image(c.left), msg_to_image(ref.left))
        np.testing.assert_array_equal(msg_to_image(c.right), msg_to_image(ref.right))


def test_jpeg_recording_is_restored_and_images_are_found_for_a_pairing(tmp_path):
    _write(tmp_path / "j.mcap", "split", jpeg_quality=95)
    recs = list(iter_recording(tmp_path / "j.mcap"))
    assert {r.schema_name for r in recs if "image_raw" in r.topic} == {"foxglove.CompressedImage"}
    caps = list(recorded_captures(recs))
    assert len(caps) == 3 and caps[1].left.encoding == "rgb8" and (caps[1].left.width, caps[1].left.height) == (32, 24)
    pairing = next(r for r in recs if r.topic.endswith("camera/stereo"))
    images = capture_images([tmp_path / "j.mcap"], pairing)
    assert [r.topic.split("/")[-2] for r in images] == ["left", "right"]


def test_calibration_loads_a_split_recording(tmp_path):
    from blightscout.commands.calib import load_recording_captures
    _write(tmp_path / "r.mcap", "split")
    caps = load_recording_captures(tmp_path / "r.mcap")
    assert [c.name for c in caps] == ["c0", "c1", "c2"] and caps[2].left.shape == (24, 32, 3)
