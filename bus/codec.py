"""Encoding and decoding of bus messages, and their schemas for MCAP.

On the wire a message is its protobuf serialization; the Zenoh attachment carries the full type name
(`blightscout.JointState`, `foxglove.RawImage`) so that any subscriber, the recorder in particular, can decode
or record it without knowing the topic table. The recorder writes these same payload bytes to MCAP with
the schema from `schema_for` (a FileDescriptorSet, as `mcap-protobuf-support` and Foxglove expect).
"""
from __future__ import annotations

from functools import lru_cache

from google.protobuf import descriptor_pb2
from google.protobuf.message import DecodeError, Message

from bus.messages import MESSAGE_TYPES


class CodecError(ValueError):
    """A payload that cannot be decoded as the type it claims."""


def encode(msg: Message) -> bytes:
    return msg.SerializeToString()


def type_name(msg_or_cls) -> str:
    return msg_or_cls.DESCRIPTOR.full_name


def attachment_for(msg: Message) -> bytes:
    return type_name(msg).encode()


def message_class(name: str) -> type[Message]:
    try:
        return MESSAGE_TYPES[name]
    except KeyError:
        raise CodecError(f"unknown message type {name!r}; known: {', '.join(sorted(MESSAGE_TYPES))}") from None


def decode(name: str, data: bytes) -> Message:
    """Parse `data` as the message type called `name` (full protobuf name)."""
    msg = message_class(name)()
    try:
        msg.ParseFromString(data)
    except DecodeError as e:
        raise CodecError(f"payload of {len(data)} bytes is not a valid {name}: {e}") from None
    return msg


@lru_cache(maxsize=None)
def schema_for(name: str) -> bytes:
    """The FileDescriptorSet (serialized) describing message type `name` and all files it depends on."""
    cls = message_class(name)
    fds = descriptor_pb2.FileDescriptorSet()
    seen: set[str] = set()

    def add(fd) -> None:
        if fd.name in seen:
            return
        seen.add(fd.name)
        for dep in fd.dependencies:
            add(dep)
        proto = descriptor_pb2.FileDescriptorProto()
        fd.CopyToProto(proto)
        fds.file.append(proto)

    add(cls.DESCRIPTOR.file)
    return fds.SerializeToString()
