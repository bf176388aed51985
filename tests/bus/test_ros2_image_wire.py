"""bus/ros2/image_wire.py reads foxglove image payloads as protobuf does: the same fields for canonical
payloads, merged ones (two messages concatenated: later scalars win, timestamps merge), unknown fields of
every wire type, and it refuses what protobuf would refuse (the bridge then decodes with protobuf)."""
from __future__ import annotations

import numpy as np
import pytest

from bus import codec
from bus.messages import CompressedImage, RawImage
from bus.ros2 import image_wire


def _expect_raw(m: RawImage) -> tuple:
    return (m.timestamp.seconds, m.timestamp.nanos, m.frame_id, m.width, m.height, m.encoding, m.step, m.data)


def _got_raw(w: image_wire.WireImage) -> tuple:
    return (w.sec, w.nanosec, w.frame_id, w.width, w.height, w.encoding, w.step, bytes(w.data))


def _raw(rng, **kw) -> RawImage:
    m = RawImage(frame_id=kw.get("frame_id", "camera_left_optical_frame"), width=int(rng.integers(0, 2**32)),
                 height=int(rng.integers(0, 5000)), encoding=kw.get("encoding", "rgb8"),
                 step=int(rng.integers(0, 2**32)), data=rng.integers(0, 256, int(rng.integers(0, 300)),
                                                                     dtype=np.uint8).tobytes())
    m.timestamp.seconds, m.timestamp.nanos = int(rng.integers(-2**40, 2**40)), int(rng.integers(0, 10**9))
    return m


# an unknown field of each wire type: 15 varint (2**40), 16 fixed64, 17 length-delimited, 18 fixed32
UNKNOWN = bytes([15 << 3 | 0]) + bytes([0x80] * 5 + [0x20]) + bytes([0x80 | 1, 1]) + bytes(8) + \
    bytes([0x88, 1, 3]) + b"abc" + bytes([0x95, 1]) + bytes(4)


def test_raw_image_fields_as_protobuf_reads_them():
    rng = np.random.default_rng(1)
    for i in range(40):
        m = _raw(rng, frame_id="é" * (i % 5), encoding=("mono8", "rgb8", "16UC1", "")[i % 4])
        payload = m.SerializeToString()
        if i % 3 == 1:
            payload = UNKNOWN + payload + UNKNOWN
        if i % 3 == 2:                      # merged: the second message's set fields win, the timestamp merges
            other = RawImage(width=7, data=b"xyz")
            other.timestamp.nanos = 5
            payload += other.SerializeToString()
        w = image_wire.parse(image_wire.RAW_IMAGE, payload)
        assert _got_raw(w) == _expect_raw(codec.decode("foxglove.RawImage", payload)), i
        if len(m.data) and i % 3 == 0:      # a view into the payload, not a copy
            assert w.data.obj is payload


def test_compressed_image_fields_as_protobuf_reads_them():
    for i, (fmt, data) in enumerate((("jpeg", b"\xff\xd8" * 100), ("png", b""), ("", b"\x00"))):
        m = CompressedImage(frame_id="f" * i, format=fmt, data=data)
        m.timestamp.seconds, m.timestamp.nanos = 1_700_000_000 + i, 123 * i
        payload = UNKNOWN + m.SerializeToString()
        w = image_wire.parse(image_wire.COMPRESSED_IMAGE, payload)
        d = codec.decode("foxglove.CompressedImage", payload)
        assert (w.sec, w.nanosec, w.frame_id, w.format, bytes(w.data)) == \
            (d.timestamp.seconds, d.timestamp.nanos, d.frame_id, d.format, d.data)


def _spec(desc) -> dict:
    return {f.name: (f.number, f.type) for f in desc.fields}


def test_the_field_numbers_and_types_are_the_schemas():
    F = RawImage.DESCRIPTOR.fields_by_name["width"]
    assert _spec(RawImage.DESCRIPTOR) == {"timestamp": (1, F.TYPE_MESSAGE), "frame_id": (7, F.TYPE_STRING),
                              "width": (2, F.TYPE_FIXED32), "height": (3, F.TYPE_FIXED32),
                              "encoding": (4, F.TYPE_STRING), "step": (5, F.TYPE_FIXED32), "data": (6, F.TYPE_BYTES)}
    assert _spec(CompressedImage.DESCRIPTOR) == {"timestamp": (1, F.TYPE_MESSAGE), "frame_id": (4, F.TYPE_STRING),
                                     "data": (2, F.TYPE_BYTES), "format": (3, F.TYPE_STRING)}
    ts = RawImage.DESCRIPTOR.fields_by_name["timestamp"].message_type
    assert _spec(ts) == {"seconds": (1, F.TYPE_INT64), "nanos": (2, F.TYPE_INT32)}


@pytest.mark.parametrize("payload", [
    RawImage(data=b"x" * 40).SerializeToString()[:-3],    # truncated data
    bytes([0x3A, 0x80]),                                  # truncated varint
    bytes([0x3A, 2, 0xFF, 0xFE]),                         # frame_id not UTF-8
    bytes([0x13]),                                        # a group (wire type 3)
    bytes([0x10, 1]),                                     # width (fixed32) sent as a varint
    bytes([0x00, 1]),                                     # field number 0
], ids=["truncated", "varint", "utf8", "group", "wire-type", "field-0"])
def test_what_protobuf_refuses_or_this_reader_does_not_take_raises(payload):
    with pytest.raises(image_wire.WireError):
        image_wire.parse(image_wire.RAW_IMAGE, payload)
