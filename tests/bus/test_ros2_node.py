"""bus.ros2's nodes over real Zenoh sessions on loopback: publish/subscribe with attachments, transient local
for late subscribers, samples without an attachment dropped (as rmw_zenoh does), and the session config
from rmw_zenoh's environment variables."""
from __future__ import annotations

import json
import threading

import pytest

from bus.ros2 import LATCHED_QOS, Ros2Config, Ros2Context
from bus.ros2 import node as ros2_node
from tests.conftest import unique_loopback_hub

WAIT_S = 10.0


def _pair(namespace=""):
    ep = unique_loopback_hub(17447)
    a = Ros2Context(Ros2Config(router="", listen=[ep], router_check_attempts=-1, namespace=namespace))
    b = Ros2Context(Ros2Config(router="", connect=[ep], router_check_attempts=-1, namespace=namespace))
    return a, b


class _Inbox:
    def __init__(self, n=1):
        self.items, self.n, self.done = [], n, threading.Event()

    def __call__(self, msg, info):
        self.items.append((msg, info))
        if len(self.items) >= self.n:
            self.done.set()


def _until(cond):
    import time
    deadline = time.monotonic() + WAIT_S
    while not cond():
        assert time.monotonic() < deadline, "condition not met in time"
        time.sleep(0.01)


def _wait_matched(ctx, token_part):
    """Until ctx sees a liveliness token containing token_part (the other side's entity is declared)."""
    import time
    deadline = time.monotonic() + WAIT_S
    while time.monotonic() < deadline:
        if any(r.ok and token_part in str(r.ok.key_expr)
               for r in ctx.session.liveliness().get("@ros2_lv/**", timeout=1.0)):
            return
        time.sleep(0.05)
    raise AssertionError(f"no token with {token_part!r}")


def test_publish_subscribe_with_attachment():
    a, b = _pair("a200_0000")
    try:
        pub = a.node("base").publisher("cmd_vel", "geometry_msgs/msg/TwistStamped")
        inbox = _Inbox(3)
        sub = b.node("husky").subscription("cmd_vel", "geometry_msgs/msg/TwistStamped", inbox)
        _wait_matched(a, "/MS/%/%a200_0000/husky/%a200_0000%cmd_vel/")
        for i in range(3):
            pub.publish({"header": {"frame_id": "base_link"}, "twist": {"linear": {"x": 0.1 * (i + 1)}}})
        assert inbox.done.wait(WAIT_S), f"received {len(inbox.items)} of 3"
        assert [round(m.twist.linear.x, 3) for m, _ in inbox.items] == [0.1, 0.2, 0.3]
        assert [i.sequence_number for _, i in inbox.items] == [1, 2, 3]
        assert all(i.publisher_gid == pub.gid for _, i in inbox.items)
        assert inbox.items[0][1].key_expr == pub.key_expr
        # a sample without an attachment is dropped, as rmw_zenoh's subscriptions do
        inbox.n, inbox.done = 4, threading.Event()
        a.session.put(pub.key_expr, b"\x00\x01\x00\x00")
        pub.publish({"twist": {"linear": {"x": 9.0}}})
        assert inbox.done.wait(WAIT_S)
        assert inbox.items[-1][0].twist.linear.x == 9.0 and sub.received == 4
        _until(lambda: sub.dropped == 1)
        # already serialized CDR: a view of part of a buffer is published as those bytes only
        from bus.ros2 import types
        cdr = bytes(types.serialize("geometry_msgs/msg/TwistStamped", {"twist": {"linear": {"x": 4.5}}}))
        inbox.n, inbox.done = 5, threading.Event()
        pub.publish_cdr(memoryview(bytearray(b"junk" + cdr + b"more"))[4:-4])
        assert inbox.done.wait(WAIT_S)
        assert inbox.items[-1][0].twist.linear.x == 4.5 and inbox.items[-1][1].sequence_number == 5
    finally:
        b.close()
        a.close()


def test_transient_local_reaches_a_late_subscriber():
    a, b = _pair()
    try:
        pub = a.node("robot_state_publisher").publisher("/robot_description", "std_msgs/msg/String", LATCHED_QOS)
        pub.publish({"data": "<robot name='old'/>"})
        pub.publish({"data": "<robot name='xarm6'/>"})
        _wait_matched(b, "/MP/%/%/robot_state_publisher/%robot_description/")
        inbox = _Inbox()
        b.node("rviz").subscription("/robot_description", "std_msgs/msg/String", inbox, qos=LATCHED_QOS)
        assert inbox.done.wait(WAIT_S), "the late subscriber got nothing"
        assert inbox.items[0][0].data == "<robot name='xarm6'/>"          # depth 1: only the newest
    finally:
        b.close()
        a.close()


def test_environment_config(monkeypatch, tmp_path):
    monkeypatch.setenv("ROS_DOMAIN_ID", "42")
    monkeypatch.setenv("ZENOH_CONFIG_OVERRIDE", 'connect/endpoints=["tcp/127.0.0.1:7999"];scouting/gossip/enabled=false')
    cfg = Ros2Config()
    assert cfg.resolved_domain_id() == 42
    c = ros2_node.zenoh_config(cfg)
    assert json.loads(c.get_json("connect/endpoints")) == ["tcp/127.0.0.1:7999"]
    assert json.loads(c.get_json("scouting/gossip/enabled")) is False and json.loads(c.get_json("mode")) == "peer"
    f = tmp_path / "session.json5"
    f.write_text('{ mode: "client", connect: { endpoints: ["tcp/127.0.0.1:7998"] } }')
    monkeypatch.delenv("ZENOH_CONFIG_OVERRIDE")
    monkeypatch.setenv("ZENOH_SESSION_CONFIG_URI", str(f))
    assert json.loads(ros2_node.zenoh_config(Ros2Config()).get_json("mode")) == "client"
    monkeypatch.setenv("ROS_DOMAIN_ID", "x")
    with pytest.raises(ValueError, match="ROS_DOMAIN_ID"):
        Ros2Config().resolved_domain_id()
    monkeypatch.setenv("ZENOH_SESSION_CONFIG_URI", str(tmp_path / "missing.json5"))
    with pytest.raises(ValueError, match="missing.json5"):
        ros2_node.zenoh_config(Ros2Config())


def test_shared_memory_follows_the_final_session_config(monkeypatch):
    """[ros2] shared_memory on, but rmw_zenoh's override (or a session config file) switching it off wins: the
    context then puts large messages as bytes, not from a shared-memory pool that would be copied out again."""
    monkeypatch.delenv(ros2_node.ENV_SESSION_CONFIG, raising=False)
    monkeypatch.delenv(ros2_node.ENV_OVERRIDE, raising=False)
    assert ros2_node._shm_enabled(ros2_node.zenoh_config(Ros2Config(router="")))
    assert not ros2_node._shm_enabled(ros2_node.zenoh_config(Ros2Config(router="", shared_memory=False)))
    monkeypatch.setenv(ros2_node.ENV_OVERRIDE, "transport/shared_memory/enabled=false")
    assert not ros2_node._shm_enabled(ros2_node.zenoh_config(Ros2Config(router="")))
    with Ros2Context(Ros2Config(router="", listen=[unique_loopback_hub(0)], router_check_attempts=-1)) as ctx:
        assert ctx.shm is None
