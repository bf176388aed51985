"""bus/ros2/localization.py's renaming for a robot that owns map -> odom (no sessions): our map -> odom becomes
its inverse odom -> <frame>, every other `map` (at any depth: markers, poses, transforms) becomes <frame>."""
from __future__ import annotations

import math

import pytest

from bus.ros2 import Ros2Config
from bus.ros2.localization import TF_TYPE, relocalize


def _tf(parent, child, x=0.0, y=0.0, yaw=0.0):
    return {"header": {"stamp": {"sec": 1, "nanosec": 2}, "frame_id": parent}, "child_frame_id": child,
            "transform": {"translation": {"x": x, "y": y, "z": 0.5},
                          "rotation": {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2), "w": math.cos(yaw / 2)}}}


def test_map_odom_inverted_and_map_renamed_everywhere():
    out = relocalize(TF_TYPE, {"transforms": [_tf("map", "odom", 1.0, 2.0, 0.5), _tf("odom", "base_link", 3.0),
                                              _tf("map", "tree_0"), _tf("world", "map")]}, "bm")["transforms"]
    inv = out[0]
    assert (inv["header"]["frame_id"], inv["child_frame_id"], inv["header"]["stamp"]) == ("odom", "bm",
                                                                                          {"sec": 1, "nanosec": 2})
    c, s = math.cos(0.5), math.sin(0.5)
    t = inv["transform"]["translation"]
    assert math.isclose(t["x"], -(c * 1 + s * 2)) and math.isclose(t["y"], -(-s * 1 + c * 2))
    assert math.isclose(t["z"], -0.5) and math.isclose(inv["transform"]["rotation"]["z"], -math.sin(0.25))
    assert out[1] == _tf("odom", "base_link", 3.0)
    assert (out[2]["header"]["frame_id"], out[2]["child_frame_id"]) == ("bm", "tree_0")
    assert (out[3]["header"]["frame_id"], out[3]["child_frame_id"]) == ("world", "bm")
    markers = {"markers": [{"header": {"frame_id": "map"}, "ns": "map"}, {"header": {"frame_id": "camera"}}]}
    assert relocalize("visualization_msgs/msg/MarkerArray", markers, "bm") == \
        {"markers": [{"header": {"frame_id": "bm"}, "ns": "map"}, {"header": {"frame_id": "camera"}}]}


def test_config_names_a_bad_mode_or_frame():
    with pytest.raises(ValueError, match="map_odom"):
        Ros2Config(map_odom="amcl")
    with pytest.raises(ValueError, match="robot_map_frame"):
        Ros2Config(robot_map_frame="odom")
