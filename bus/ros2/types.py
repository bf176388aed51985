"""ROS 2 message types without ROS: rosbags' typestore (the ROS distribution's own message definitions),
RIHS01 type hashes, CDR (de)serialization, and messages built from plain dicts.

`build(typename, {...})` fills every field the dict leaves out with its zero value (as a ROS message
constructor does), turns nested dicts into messages and numeric lists/bytes into numpy arrays, so callers
write only the fields they mean: `build("geometry_msgs/msg/Twist", {"linear": {"x": 0.2}})`.
"""
from __future__ import annotations

import functools
from typing import Any

import numpy as np

DISTROS = ("jazzy", "kilted", "humble")

_DTYPES = {"bool": np.bool_, "byte": np.uint8, "octet": np.uint8, "char": np.uint8, "uint8": np.uint8,
           "int8": np.int8, "uint16": np.uint16, "int16": np.int16, "uint32": np.uint32, "int32": np.int32,
           "uint64": np.uint64, "int64": np.int64, "float32": np.float32, "float64": np.float64}


@functools.cache
def typestore(distro: str = "jazzy"):
    """rosbags' typestore of a ROS 2 distribution (its message definitions and hashes)."""
    from rosbags.typesys import Stores, get_typestore
    if distro not in DISTROS:
        raise ValueError(f"ROS 2 distribution {distro!r}: one of {', '.join(DISTROS)}")
    return get_typestore(getattr(Stores, f"ROS2_{distro.upper()}"))


#: What rmw_zenoh on Humble puts where Jazzy puts the RIHS01 hash (key expressions and liveliness tokens):
#: Humble has no type hashes, and rmw_zenoh's humble branch keeps the chunk as this constant
#: (rmw_zenoh_cpp/src/detail/rmw_service_data.cpp, humble branch:
#: `const char * type_hash_c_str = "TypeHashNotSupported";`).
HUMBLE_TYPE_HASH = "TypeHashNotSupported"


@functools.cache
def type_hash(ros_type: str, distro: str = "jazzy") -> str:
    """The type hash chunk rmw_zenoh announces for a message type: RIHS01 (`RIHS01_df66...` for
    std_msgs/msg/String) on Jazzy/Kilted, HUMBLE_TYPE_HASH on Humble."""
    store = typestore(distro)
    if ros_type not in store.fielddefs:
        raise ValueError(f"unknown ROS message type {ros_type!r} (not in rosbags' {distro} store)")
    if distro == "humble":
        return HUMBLE_TYPE_HASH
    return store.hash_rihs01(ros_type)


def _zero(node: tuple, store) -> Any:
    kind, spec = node
    kname = getattr(kind, "name", kind)
    if kname == "BASE":
        base = spec[0]
        return "" if base in ("string", "wstring") else False if base == "bool" else \
            0.0 if base.startswith("float") else 0
    if kname == "NAME":
        return build(spec, {}, store)
    sub, n = spec
    sub_kind = getattr(sub[0], "name", sub[0])
    if sub_kind == "BASE" and sub[1][0] in _DTYPES:
        return np.zeros(n if kname == "ARRAY" else 0, dtype=_DTYPES[sub[1][0]])
    return [_zero(sub, store) for _ in range(n)] if kname == "ARRAY" else []


def _value(node: tuple, value: Any, store) -> Any:
    kind, spec = node
    kname = getattr(kind, "name", kind)
    if kname == "BASE":
        return value
    if kname == "NAME":
        return build(spec, value, store) if isinstance(value, dict) else value
    sub, n = spec
    sub_kind = getattr(sub[0], "name", sub[0])
    if sub_kind == "BASE" and sub[1][0] in _DTYPES:
        dt = _DTYPES[sub[1][0]]
        if isinstance(value, (bytes, bytearray, memoryview)):
            arr = np.frombuffer(value, dtype=dt)
        else:
            arr = np.asarray(value, dtype=dt)
        if kname == "ARRAY" and len(arr) != n:
            raise ValueError(f"array of {n} {sub[1][0]} expected, got {len(arr)}")
        return arr
    return [_value(sub, v, store) for v in value]


def build(ros_type: str, fields: dict | None = None, store=None) -> Any:
    """A rosbags message of `ros_type` from a (partial) dict; missing fields are zero."""
    store = store or typestore()
    fields = fields or {}
    try:
        _, defs = store.fielddefs[ros_type]
    except KeyError:
        raise ValueError(f"unknown ROS message type {ros_type!r}") from None
    names = {name for name, _ in defs}
    unknown = set(fields) - names
    if unknown:
        raise ValueError(f"{ros_type} has no field(s) {', '.join(sorted(unknown))}")
    kwargs = {name: (_value(node, fields[name], store) if name in fields else _zero(node, store))
              for name, node in defs}
    return store.types[ros_type](**kwargs)


def serialize(ros_type: str, msg: Any, distro: str = "jazzy") -> bytes:
    """CDR (little endian, with the 4-byte encapsulation header) of a message or a dict."""
    store = typestore(distro)
    if isinstance(msg, dict):
        msg = build(ros_type, msg, store)
    return store.serialize_cdr(msg, ros_type)


def deserialize(ros_type: str, data: bytes | memoryview, distro: str = "jazzy") -> Any:
    return typestore(distro).deserialize_cdr(data, ros_type)
