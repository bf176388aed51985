"""The robot's URDF as a `robot_description` channel, the way ROS tools publish it, inside our recordings.

Foxglove's 3D panel and Rerun's MCAP loader (its `urdf` decoder) both draw a robot from a channel whose topic
ends in `robot_description` carrying a ROS 2 `std_msgs/msg/String` (schema encoding `ros2msg`, message
encoding `cdr`); the links then move with the tf tree (`drivers/tf`, `drivers/tf_static`, frame ids = URDF link
names). The recorder writes this channel at the start of every file from the run's `*.urdf` attachment. It is
the one channel of a recording that did not travel on the bus (the bus carries protobuf only).
"""
from __future__ import annotations

import struct

from bus import topics

SCHEMA_NAME = "std_msgs/msg/String"
SCHEMA_ENCODING = "ros2msg"
SCHEMA_DATA = b"string data"
MESSAGE_ENCODING = "cdr"
_CDR_LE_HEADER = b"\x00\x01\x00\x00"   # encapsulation: plain CDR, little endian
ROBOT_DESCRIPTION = "robot_description"   # the channel's name below the robot (not a bus topic: never replayed)


def robot_description_key(robot: str) -> str:
    """The channel's topic: `blightscout/<robot>/robot_description`."""
    return f"{topics.PREFIX}/{robot}/{ROBOT_DESCRIPTION}"


def string_cdr(text: str) -> bytes:
    """CDR of a std_msgs/msg/String: the encapsulation header, the length (with the NUL), UTF-8 and a NUL."""
    data = text.encode("utf-8") + b"\x00"
    return _CDR_LE_HEADER + struct.pack("<I", len(data)) + data
