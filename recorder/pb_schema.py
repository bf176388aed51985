"""Protobuf schemas as MCAP stores them: FileDescriptorSet bytes <-> message classes.

The recorder never needs the bus's generated classes: a recording carries, per channel, the full
FileDescriptorSet of its message type, and `message_class(schema_name, schema_data)` builds a decoder class
from it in a private descriptor pool (cached), exactly as an independent reader (Foxglove, Rerun) would.
"""
from __future__ import annotations

import functools

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from google.protobuf.message import Message


def file_descriptor_set(message_class: type[Message]) -> bytes:
    """Serialized FileDescriptorSet holding the file of `message_class` and every file it imports (deps first)."""
    fds = descriptor_pb2.FileDescriptorSet()
    seen: set[str] = set()

    def add(fd) -> None:
        if fd.name in seen:
            return
        for dep in fd.dependencies:
            add(dep)
        seen.add(fd.name)
        fd.CopyToProto(fds.file.add())

    add(message_class.DESCRIPTOR.file)
    return fds.SerializeToString()


@functools.lru_cache(maxsize=256)
def message_class(schema_name: str, schema_data: bytes) -> type[Message]:
    """A protobuf message class for `schema_name` built from a serialized FileDescriptorSet."""
    fds = descriptor_pb2.FileDescriptorSet.FromString(schema_data)
    pool = descriptor_pool.DescriptorPool()
    pending = {f.name: f for f in fds.file}

    def add(name: str) -> None:
        f = pending.pop(name, None)
        if f is None:
            return
        for dep in f.dependency:
            add(dep)
        pool.Add(f)

    for name in list(pending):
        add(name)
    try:
        desc = pool.FindMessageTypeByName(schema_name)
    except KeyError as e:
        raise ValueError(f"schema {schema_name!r} is not in its FileDescriptorSet "
                         f"(files: {[f.name for f in fds.file]})") from e
    return message_factory.GetMessageClass(desc)


def decode(schema_name: str, schema_data: bytes, payload: bytes) -> Message:
    """Decode one protobuf payload with the schema stored beside it."""
    return message_class(schema_name, schema_data).FromString(payload)
