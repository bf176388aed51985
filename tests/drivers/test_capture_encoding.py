"""The one-copy StereoCapture encoder produces exactly what protobuf parses as the reference message."""
from __future__ import annotations

import numpy as np
import pytest

from bus import messages as m
from bus.convert import image_to_msg, joint_state_msg, msg_to_image
from drivers.camera_service import sim_truth_msg
from drivers.capture_encoding import encode_stereo_capture, raw_image_bytes, raw_image_parts, sim_truth_parts


def _reference(base, left, right, extras):
    ref = m.StereoCapture()
    ref.CopyFrom(base)
    image_to_msg(left, 11, "firefly_left", out=ref.left)
    image_to_msg(right, 12, "firefly_right", out=ref.right)
    t = sim_truth_msg(extras)
    if t is not None:
        ref.sim_truth.CopyFrom(t)
    return ref


@pytest.mark.parametrize("with_truth", [False, True])
def test_fast_encoding_equals_protobuf(with_truth):
    rng = np.random.default_rng(1)
    left = rng.integers(0, 256, (1080, 1440, 3), dtype=np.uint8)
    right = rng.integers(0, 256, (1080, 1440, 3), dtype=np.uint8)
    extras = {}
    if with_truth:
        ids = rng.integers(-1, 300, (1080, 1440)).astype(np.int32)
        extras = {"instance_ids": ids, "instance_classes": {3: 0, 7: 1},
                  "depth": rng.random((1080, 1440)).astype(np.float32)}
    base = m.StereoCapture(capture_id="c-1", trigger_seq=300, trigger_stamp_ns=10, left_stamp_ns=11,
                           right_stamp_ns=12, exposure_us=100.0, flash_ms=200.0, simulated=True, source="fake:x")
    base.joint_state.CopyFrom(joint_state_msg(np.arange(6) * 0.1, 10, np.ones(6)))
    payload = encode_stereo_capture(base, raw_image_parts(left, 11, "firefly_left"),
                                    raw_image_parts(right, 12, "firefly_right"), sim_truth_parts(extras))
    got = m.StereoCapture()
    got.ParseFromString(payload)
    assert got == _reference(base, left, right, extras)
    np.testing.assert_array_equal(msg_to_image(got.left), left)
    np.testing.assert_array_equal(msg_to_image(got.right), right)
    assert got.left.timestamp.ToNanoseconds() == 11 and got.left.step == 1440 * 3


def test_raw_image_bytes_and_noncontiguous_input():
    img = np.arange(4 * 6 * 3, dtype=np.uint8).reshape(4, 6, 3)[:, ::2]  # a strided view
    msg = m.RawImage()
    msg.ParseFromString(raw_image_bytes(raw_image_parts(img, 5, "cam")))
    np.testing.assert_array_equal(msg_to_image(msg), img)


def test_pairing_without_images_is_the_base_plus_truth():
    base = m.StereoCapture(capture_id="c-2", trigger_stamp_ns=7, left_frame_id="l", right_frame_id="r")
    got = m.StereoCapture.FromString(encode_stereo_capture(base, truth=sim_truth_parts(
        {"instance_ids": np.zeros((2, 3), np.int32)})))
    assert not got.HasField("left") and not got.HasField("right") and got.sim_truth.width == 3
    assert got.capture_id == "c-2" and got.left_frame_id == "l"


def test_base_must_not_carry_images():
    base = m.StereoCapture()
    base.left.width = 1
    with pytest.raises(ValueError, match="base: must not carry"):
        encode_stereo_capture(base, [], [])
