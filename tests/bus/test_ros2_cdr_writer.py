"""The hand-written CDR (bus/ros2/cdr_writer.py) is byte for byte what rosbags' serializer writes, for
every alignment case (frame ids, encodings and formats of every length mod 4, odd widths, empty data), and
rosbags decodes it back to the same fields."""
from __future__ import annotations

import itertools

import numpy as np
import pytest

from bus.ros2 import cdr_writer, types

STORE = types.typestore()


def _rosbags(ros_type: str, fields: dict) -> bytes:
    return bytes(types.serialize(ros_type, fields))


@pytest.mark.parametrize("frame_len,enc_len", list(itertools.product(range(5), range(5))))
def test_image_matches_rosbags(frame_len, enc_len):
    rng = np.random.default_rng(frame_len * 5 + enc_len)
    frame_id = "é" + "x" * (frame_len - 2) if frame_len >= 2 else "x" * frame_len   # frame_len UTF-8 bytes
    encoding = ("", "mono8", "mono16", "bayer_rggb8", "rgb8")[enc_len]              # lengths 0 mod 4, 1, 2, 3, 0
    for width, height, channels, big in ((1, 1, 3, 0), (7, 3, 1, 1), (13, 5, 2, 0), (0, 0, 3, 0)):
        step = width * channels
        data = rng.integers(0, 256, height * step, dtype=np.uint8).tobytes()
        sec, nanosec = int(rng.integers(-2**31, 2**31)), int(rng.integers(0, 10**9))
        ours = cdr_writer.image(sec, nanosec, frame_id, height, width, encoding, big, step, memoryview(data))
        fields = {"header": {"stamp": {"sec": sec, "nanosec": nanosec}, "frame_id": frame_id}, "height": height,
                  "width": width, "encoding": encoding, "is_bigendian": big, "step": step, "data": data}
        assert ours == _rosbags("sensor_msgs/msg/Image", fields), (frame_id, encoding, width, height)
        back = types.deserialize("sensor_msgs/msg/Image", ours)
        assert (back.header.stamp.sec, back.header.stamp.nanosec, back.header.frame_id) == (sec, nanosec, frame_id)
        assert (back.height, back.width, back.encoding, back.is_bigendian, back.step) == \
            (height, width, encoding, big, step)
        assert bytes(back.data) == data


@pytest.mark.parametrize("frame_len,fmt_len", list(itertools.product(range(5), range(5))))
def test_compressed_image_matches_rosbags(frame_len, fmt_len):
    frame_id = "camera_left"[:frame_len]
    fmt = "rgb8; jpeg compressed bgr8"[: 20 + fmt_len] if fmt_len else ""
    for n in (0, 1, 2, 3, 5, 1021):
        data = bytes(range(256)) * (n // 256) + bytes(range(n % 256))
        ours = cdr_writer.compressed_image(1_700_000_000, 999_999_999, frame_id, fmt, data)
        fields = {"header": {"stamp": {"sec": 1_700_000_000, "nanosec": 999_999_999}, "frame_id": frame_id},
                  "format": fmt, "data": data}
        assert ours == _rosbags("sensor_msgs/msg/CompressedImage", fields), (frame_id, fmt, n)
        back = types.deserialize("sensor_msgs/msg/CompressedImage", ours)
        assert (back.header.frame_id, back.format, bytes(back.data)) == (frame_id, fmt, data)


def test_data_may_be_an_array_or_a_view_and_out_of_range_fields_raise():
    img = np.arange(2 * 3 * 3, dtype=np.uint8).reshape(2, 3, 3)
    a = cdr_writer.image(1, 2, "f", 2, 3, "rgb8", 0, 9, img)
    assert a == cdr_writer.image(1, 2, "f", 2, 3, "rgb8", 0, 9, img.tobytes())
    assert a[:4] == cdr_writer.ENCAPSULATION and a.endswith(img.tobytes())
    with pytest.raises(Exception):                       # noqa: B017 - struct.error: sec beyond int32
        cdr_writer.image(2**31, 0, "f", 2, 3, "rgb8", 0, 9, img)


def test_joint_state_matches_rosbags():
    rng = np.random.default_rng(7)
    cases = [([], [], [], []), (["joint1"], [0.5], [], []), (["j"] * 3, [], [1.0, 2.0, 3.0], [])]
    for n in range(1, 8):
        names = [f"joint{i + 1}" + "x" * (i % 4) for i in range(n)]
        q = rng.normal(size=n).tolist()
        cases.append((names, q, rng.normal(size=n).tolist() if n % 2 else [], rng.normal(size=n).tolist()))
    for k, (names, q, dq, eff) in enumerate(cases):
        for frame_id in ("", "base", "world_x"):
            ours = cdr_writer.joint_state(k, 1000 * k, frame_id, names, q, dq, eff)
            fields = {"header": {"stamp": {"sec": k, "nanosec": 1000 * k}, "frame_id": frame_id}, "name": names,
                      "position": q, "velocity": dq, "effort": eff}
            assert ours == _rosbags("sensor_msgs/msg/JointState", fields), (names, q, dq, eff, frame_id)
            back = types.deserialize("sensor_msgs/msg/JointState", ours)
            assert list(back.name) == names and back.position.tolist() == q and back.effort.tolist() == eff
