"""Nodes over real Zenoh sessions on loopback: threads in one process, and two separate processes."""
from __future__ import annotations

import contextlib
import queue
import threading
import time

import numpy as np
import pytest

from bus import topics
from bus.messages import ArmGoal, JointState, RawImage
from bus.node import BusTimeout, Node, RemoteError, RequestCancelled, spawn_process
from bus.rendezvous import BusStartError


def _wait(q: queue.Queue, timeout: float = 10.0):
    return q.get(timeout=timeout)


def test_two_processes_exchange_a_full_image_and_a_joint_state(bus_config):
    proc = spawn_process("tests.bus.echo_node:make_echo", bus_config.hub)
    node = Node("tester", bus_config)
    deadline = time.time() + 30
    while True:               # the echo process is the hub; a member without its hub fails fast, so retry
        try:
            node.open()
            break
        except BusStartError:
            assert time.time() < deadline, "the echo process never listened"
    try:
        images, joints = queue.Queue(), queue.Queue()
        node.subscribe(topics.CAMERA_RIGHT_IMAGE, images.put, newest_only=False)
        node.subscribe(topics.ARM_JOINT_STATE, joints.put, robot="echo")
        img_pub = node.publisher(topics.CAMERA_LEFT_IMAGE)
        js_pub = node.publisher(topics.ARM_JOINT_STATE)
        # wait until the echo process serves (it is up and connected)
        deadline = time.time() + 30
        while True:
            try:
                reply = node.request(topics.ARM_GOAL, ArmGoal(goal_id="g1"), timeout_s=1.0)
                break
            except BusTimeout:
                assert time.time() < deadline, "echo process never answered"
        assert reply.ok and reply.goal_id == "g1" and reply.message == "echo"
        frame = np.random.default_rng(0).integers(0, 255, (1080, 1440, 3), dtype=np.uint8)
        img = RawImage(width=1440, height=1080, encoding="rgb8", step=1440 * 3, data=frame.tobytes())
        # camera topics are newest-wins (dropped under congestion, by design), and the echo's subscriptions
        # take a moment to reach this process: send until one frame has made the round trip
        deadline = time.time() + 20
        while True:
            img_pub.put(img)
            js_pub.put(JointState(stamp_ns=123, position=[0.1, -0.2, 0.3, 0.0, 0.5, 1.5], seq=41))
            try:
                back = images.get(timeout=1.0)
                break
            except queue.Empty:
                assert time.time() < deadline, "no image came back from the echo process"
        got = np.frombuffer(back.data, np.uint8).reshape(back.height, back.width, 3)
        np.testing.assert_array_equal(got, frame)
        js = _wait(joints)
        assert js.seq == 42 and js.stamp_ns == 123 and list(js.position)[4] == 0.5
    finally:
        node.close()
        proc.terminate()
        proc.join(timeout=10)
    assert proc.exitcode == 0, "the node process must exit cleanly on SIGTERM"


@contextlib.contextmanager
def _arm_goal_server(bus_config, handler):
    """A node serving arm/goal with `handler`, run in a thread of this process; yields a client node. The
    server's thread must have ended once the block is left."""
    class Server(Node):
        def setup(self):
            self.serve(topics.ARM_GOAL, handler)

    server = Server("server", bus_config, role="hub")
    t = server.run_in_thread()
    client = Node("client", bus_config)
    try:
        yield client
    finally:
        client.close()
        server.stop()
        t.join(timeout=5)
    assert not t.is_alive()


def test_threads_in_one_process_and_error_replies(bus_config):
    def refuse(goal):
        raise ValueError(f"refused {goal.goal_id}")

    with _arm_goal_server(bus_config, refuse) as client:
        deadline = time.time() + 10
        while True:
            try:
                client.request(topics.ARM_GOAL, ArmGoal(goal_id="bad"), timeout_s=1.0)
            except RemoteError as e:
                assert "refused bad" in str(e)
                break
            except BusTimeout:
                assert time.time() < deadline
        with pytest.raises(TypeError, match="JointState"):
            client.publisher(topics.ARM_JOINT_STATE).put(ArmGoal())


def test_request_without_server_times_out_with_a_clear_message(bus_config):
    with Node("lonely", bus_config, role="hub") as n:
        with pytest.raises(BusTimeout, match="drivers node"):
            n.request(topics.CAMERA_CAPTURE, topics.CAMERA_CAPTURE.message_type(), timeout_s=0.3)


def test_a_cancellable_request_gets_its_reply_its_error_and_its_timeout(bus_config):
    """request(cancel=...) answers as the plain request does: the reply, RemoteError, BusTimeout."""
    def answer(goal):
        if goal.goal_id == "bad":
            raise ValueError("refused")
        return topics.ARM_GOAL.reply_type(goal_id=goal.goal_id, ok=True)

    never = threading.Event()
    with _arm_goal_server(bus_config, answer) as client:
        deadline = time.time() + 10
        while True:  # until the server is routable
            try:
                r = client.request(topics.ARM_GOAL, ArmGoal(goal_id="g1"), timeout_s=1.0, cancel=never)
                break
            except BusTimeout:
                assert time.time() < deadline, "the server never became routable"
        assert r.ok and r.goal_id == "g1"
        with pytest.raises(RemoteError, match="refused"):
            client.request(topics.ARM_GOAL, ArmGoal(goal_id="bad"), timeout_s=5.0, cancel=never)
    with Node("lonely", bus_config, role="hub") as n:
        with pytest.raises(BusTimeout, match="drivers node"):
            n.request(topics.CAMERA_CAPTURE, topics.CAMERA_CAPTURE.message_type(), timeout_s=0.3, cancel=never)


def test_a_stop_ends_a_request_waiting_on_a_slow_server(bus_config):
    """A request whose server holds it for its whole timeout ends with RequestCancelled once `cancel` is set
    (a Ctrl-C during a capture wait), not at the timeout."""
    held, release, stop = threading.Event(), threading.Event(), threading.Event()

    def hold(goal):
        held.set()
        release.wait(30)
        return topics.ARM_GOAL.reply_type(goal_id=goal.goal_id, ok=True)

    with _arm_goal_server(bus_config, hold) as client:
        errors: list[BaseException] = []

        def ask():
            try:
                while not held.is_set():   # until the query is routable and the server holds it
                    try:
                        client.request(topics.ARM_GOAL, ArmGoal(goal_id="slow"), timeout_s=60.0, cancel=stop)
                    except BusTimeout:
                        continue
            except BaseException as e:  # noqa: BLE001 - looked at below
                errors.append(e)

        t = threading.Thread(target=ask)
        t.start()
        try:
            assert held.wait(20), "the server never got the request"
            stop.set()
            t.join(20)
            assert not t.is_alive(), "the request did not end on cancel"
            assert len(errors) == 1 and isinstance(errors[0], RequestCancelled), errors
            with pytest.raises(RequestCancelled, match="not sent"):
                client.request(topics.ARM_GOAL, ArmGoal(goal_id="after"), timeout_s=5.0, cancel=stop)
        finally:
            release.set()


def test_a_server_that_answers_too_late_is_a_timeout_not_a_remote_error(bus_config):
    """Zenoh answers a query that reached a queryable but got no reply in time with an error reply of its
    own ("Timeout"): the requester must see BusTimeout (retry), not RemoteError (the server refused)."""
    release = threading.Event()

    def answer_late(goal):
        release.wait(10)
        return topics.ARM_GOAL.reply_type(goal_id=goal.goal_id, ok=True)

    with _arm_goal_server(bus_config, answer_late) as client:
        try:
            deadline = time.time() + 10
            while True:  # until the query is routable: then the slow handler holds it past the timeout
                with pytest.raises(BusTimeout) as e:
                    client.request(topics.ARM_GOAL, ArmGoal(goal_id="slow"), timeout_s=0.5)
                if "did not answer in time" in str(e.value):
                    break
                assert "is the drivers node running" in str(e.value)
                assert time.time() < deadline, "the query never became routable"
        finally:
            release.set()   # before the server stops: its handler is still waiting


def test_a_newest_only_subscription_keeps_the_newest_n_while_its_callback_is_busy(bus_config):
    """newest_only with newest=3: while the callback holds the first sample, later ones replace the oldest of
    three waiting (what the ROS 2 bridge's camera subscriptions use)."""
    busy, got, fifo = threading.Event(), [], queue.Queue()

    def slow(key, payload, type_name, stamp):  # noqa: ARG001
        got.append(int(payload))
        busy.wait(10)

    with Node("ring_sub", bus_config, role="hub") as sub, Node("ring_pub", bus_config) as pub:
        sub.subscribe_raw("test/ring", slow, newest_only=True, newest=3)
        sub.subscribe_raw("test/ring", lambda k, p, t, s: fifo.put(int(p)))     # every sample, in order
        out = pub.raw_publisher("test/ring", "test.Int")
        deadline = time.monotonic() + 10
        while not got:                                   # until the ring subscription is matched
            assert time.monotonic() < deadline, "no sample arrived"
            out.put_bytes(b"0", "test.Int")
            time.sleep(0.05)
        for i in range(1, 12):
            out.put_bytes(str(i).encode(), "test.Int")
        while _wait(fifo) != 11:                         # the session has handed 11 to both subscriptions
            pass
        busy.set()
        deadline = time.monotonic() + 10
        while len(got) < 4 or got[-1] != 11:
            assert time.monotonic() < deadline, got
            time.sleep(0.02)
        assert got == [0, 9, 10, 11]
