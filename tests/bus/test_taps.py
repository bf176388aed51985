"""bus/taps.py: a tap on a key expression gets every payload a topic publisher of a matching key puts (the
publisher's own bytes object, after the put), including publishers declared before the tap; raw publishers
are not tapped; a tap that raises is counted and never fails the put; publishers are registered while they
exist. One real Zenoh session on loopback (no subscriber needed: a tap is not a subscription)."""
from __future__ import annotations

import numpy as np

from bus import taps, topics
from bus.convert import joint_state_msg
from bus.node import Node


def test_taps_see_what_topic_publishers_put_and_never_fail_them(bus_config):
    node = Node("tapped", bus_config, role="hub").open()
    try:
        left_key = topics.CAMERA_LEFT_IMAGE.key("test")
        early = node.publisher(topics.CAMERA_LEFT_IMAGE)               # declared before any tap
        assert taps.has_publisher(left_key)
        got = []
        h = taps.add("blightscout/test/drivers/camera/*/image_raw", lambda k, p, t: got.append((k, p, t)))
        bad = taps.add(topics.ARM_JOINT_STATE.key("*"), lambda k, p, t: 1 / 0)
        try:
            payload = b"\x08\x01" * 10
            early.put_bytes(payload, "foxglove.RawImage")
            right = node.publisher(topics.CAMERA_RIGHT_IMAGE)
            right.put_bytes(b"r", "foxglove.RawImage")
            node.raw_publisher(left_key, "foxglove.RawImage").put_bytes(b"raw", "foxglove.RawImage")
            js = node.publisher(topics.ARM_JOINT_STATE)
            msg = joint_state_msg(np.zeros(6), 5, seq=1)
            js.put(msg)                                                  # its tap raises: counted, not raised
            assert js.count == 1 and taps.errors[topics.ARM_JOINT_STATE.key("test")] >= 1
            assert [(k, t) for k, _p, t in got] == [(left_key, "foxglove.RawImage"),
                                                    (topics.CAMERA_RIGHT_IMAGE.key("test"), "foxglove.RawImage")]
            assert got[0][1] is payload                                  # the publisher's own bytes, not a copy
            taps.remove(h)
            early.put_bytes(payload, "foxglove.RawImage")
            assert len(got) == 2
        finally:
            taps.remove(h)
            taps.remove(bad)
        early.undeclare()
        assert not taps.has_publisher(left_key)
    finally:
        node.close()


def test_a_large_frame_nobody_subscribes_to_is_tapped_not_put(bus_config):
    """A newest-only publisher's large payload with no matching subscriber is handed to the taps but not put
    (`unmatched`); once a subscriber of another session matches, it is put and arrives; a reliable publisher
    of the same topic always puts."""
    import time

    import zenoh

    from bus import shm
    from bus.session import open_session, zenoh_config

    node = Node("tapped", bus_config, role="hub").open()
    member = None
    try:
        key = topics.CAMERA_LEFT_IMAGE.key("test")
        pub = node.publisher(topics.CAMERA_LEFT_IMAGE)
        reliable = node.publisher(topics.CAMERA_LEFT_IMAGE, reliable=True)
        got = []
        h = taps.add(key, lambda k, p, t: got.append(p))
        try:
            frame = b"\x01" * shm.THRESHOLD_BYTES
            pub.put_bytes(frame, "foxglove.RawImage")
            reliable.put_bytes(frame, "foxglove.RawImage")
            assert (pub.unmatched, reliable.unmatched, pub.count) == (1, 0, 1)
            assert got == [frame, frame]                                    # the taps had both
            pub.put_bytes(b"small", "foxglove.RawImage")
            assert pub.unmatched == 1                                       # small payloads always go out
            member = open_session(config=zenoh_config(bus_config, "member"))
            sub = member.declare_subscriber(key, zenoh.handlers.FifoChannel(16))
            deadline = time.monotonic() + 20
            while not pub.matching:
                assert time.monotonic() < deadline, "the member's subscription never reached the hub"
                time.sleep(0.02)
            pub.put_bytes(frame, "foxglove.RawImage")
            assert pub.unmatched == 1
            s = sub.try_recv()
            while s is None:                                 # bounded: the put is on its way
                assert time.monotonic() < deadline, "the matched frame never arrived"
                time.sleep(0.01)
                s = sub.try_recv()
            assert s.payload.to_bytes() == frame
        finally:
            taps.remove(h)
    finally:
        if member is not None:
            member.close()
        node.close()
