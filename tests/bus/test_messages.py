"""Every message type round-trips through the codec, and the generated code is current."""
from __future__ import annotations

import importlib.util

import pytest
from google.protobuf.descriptor import FieldDescriptor as F

from bus import codec
from bus.messages import MESSAGE_TYPES, StereoCapture


def _fill(msg, depth: int = 0) -> None:
    """Set every field of msg to a non-default value (recursing into sub-messages)."""
    for f in msg.DESCRIPTOR.fields:
        repeated = f.is_repeated
        if f.message_type is not None and f.message_type.GetOptions().map_entry:
            getattr(msg, f.name)[7] = _scalar(f.message_type.fields_by_name["value"])
            continue
        if f.type == F.TYPE_MESSAGE:
            if depth > 3:
                continue
            sub = getattr(msg, f.name).add() if repeated else getattr(msg, f.name)
            _fill(sub, depth + 1)
            continue
        v = _scalar(f)
        if repeated:
            getattr(msg, f.name).extend([v, v])
        else:
            setattr(msg, f.name, v)


def _scalar(f):
    if f.type == F.TYPE_MESSAGE:
        return None
    if f.type == F.TYPE_ENUM:
        return f.enum_type.values[-1].number
    return {
        F.TYPE_DOUBLE: 1.5, F.TYPE_FLOAT: 2.5, F.TYPE_BOOL: True, F.TYPE_STRING: "x/y", F.TYPE_BYTES: b"\x00\x01\xff",
    }.get(f.type, 7)


@pytest.mark.parametrize("name", sorted(MESSAGE_TYPES))
def test_every_message_round_trips(name):
    msg = MESSAGE_TYPES[name]()
    _fill(msg)
    data = codec.encode(msg)
    assert len(data) > 0
    back = codec.decode(name, data)
    assert back == msg
    assert codec.type_name(back) == name
    assert codec.schema_for(name)  # a FileDescriptorSet for MCAP


def test_decode_errors_name_the_type():
    with pytest.raises(codec.CodecError, match="blightscout.JointState"):
        codec.decode("blightscout.JointState", b"\xff\xff\xff")
    with pytest.raises(codec.CodecError, match="unknown message type"):
        codec.decode("nope.Nothing", b"")


def test_stereo_capture_nests_foxglove_raw_image():
    c = StereoCapture(capture_id="c1")
    c.left.width, c.left.height, c.left.encoding = 4, 2, "rgb8"
    c.left.data = bytes(24)
    assert codec.decode("blightscout.StereoCapture", codec.encode(c)).left.encoding == "rgb8"


@pytest.mark.skipif(importlib.util.find_spec("grpc_tools") is None, reason="grpcio-tools (test/dev extra) missing")
def test_generated_code_is_current():
    from bus.regenerate import check

    assert check() == [], "bus/generated is stale: run python -m bus.regenerate"


def test_generated_code_is_compared_by_meaning():
    """The staleness check compares the embedded message descriptors: a renamed message is stale, a different
    protoc version stamp in the header comment is not."""
    from bus.regenerate import OUT_DIR, _meaning

    text = (OUT_DIR / "blightscout" / "messages_pb2.py").read_text()
    assert "JointState" in text
    ref = _meaning("messages_pb2.py", text)
    restamped = text.replace("# Protobuf Python Version:", "# Protobuf Python Version: 0 /")
    assert _meaning("messages_pb2.py", restamped) == ref
    assert _meaning("messages_pb2.py", text.replace("JointState", "JointStatX")) != ref
