"""Joining the bus: atomic hub binding, fail-fast members with the cause in one line, private run buses."""
from __future__ import annotations

import threading
import time

import pytest

from bus import topics
from bus.messages import JointState
from bus.node import Node, alive_nodes
from bus.rendezvous import BusStartError, is_loopback, join, split_endpoint
from bus.session import AuthConfig, BusConfig


@pytest.fixture
def private_hub():
    """A hub on a port the kernel chose (never a port picked by checking whether it is free)."""
    j = join(BusConfig(robot="test", hub="tcp/127.0.0.1:0"), "private")
    yield j
    j.session.close()


def test_endpoints_are_parsed_and_classified():
    assert split_endpoint("tcp/127.0.0.1:7447#iface=lo") == ("tcp", "127.0.0.1", 7447)
    assert split_endpoint("tcp/[::1]:7447") == ("tcp", "::1", 7447)
    assert is_loopback("tcp/127.0.0.2:1") and is_loopback("unixsock-stream//tmp/x.sock")
    assert not is_loopback("tcp/10.0.0.5:7447") and not is_loopback("tls/robot.local:7447")
    with pytest.raises(ValueError, match="out of range 0-65535"):
        BusConfig(hub="tcp/127.0.0.1:70000")


def test_a_private_hub_publishes_the_port_it_bound_and_members_join_it(private_hub):
    proto, host, port = split_endpoint(private_hub.hub)
    assert (proto, host) == ("tcp", "127.0.0.1") and port and port > 0 and private_hub.role == "hub"
    m = join(BusConfig(robot="test", hub=private_hub.hub), "member")
    try:
        assert m.role == "member"
        deadline = time.monotonic() + 5
        while not m.session.info.peers_zid() and time.monotonic() < deadline:
            time.sleep(0.02)
        assert private_hub.session.info.zid() in m.session.info.peers_zid()
    finally:
        m.session.close()


def test_a_taken_hub_port_fails_at_once_naming_it(private_hub):
    t0 = time.monotonic()
    with pytest.raises(BusStartError) as e:
        join(BusConfig(hub=private_hub.hub), "hub")
    assert time.monotonic() - t0 < 2.0
    msg = str(e.value)
    assert "\n" not in msg and private_hub.hub in msg and "Address already in use" in msg and ".rs:" not in msg


def test_a_member_without_a_hub_fails_within_its_timeout(private_hub):
    # a port nothing listens on: the private hub's session is closed first, so its port is free again
    hub = private_hub.hub
    private_hub.session.close()
    t0 = time.monotonic()
    with pytest.raises(BusStartError, match="nothing listens there") as e:
        join(BusConfig(hub=hub, connect_timeout_s=0.5), "member")
    assert time.monotonic() - t0 < 3.0 and hub in str(e.value)


def test_wrong_credentials_are_told_apart_from_a_missing_hub(tmp_path):
    users = tmp_path / "users.txt"
    users.write_text("driver:driverpw\nplanner:plannerpw\n")
    hub = join(BusConfig(hub="tcp/127.0.0.1:0", mode="router", listen=[],
                         auth=AuthConfig(user="driver", password="driverpw", dictionary_file=str(users))), "private")
    try:
        ok = join(BusConfig(hub=hub.hub, mode="client", listen=[],
                            auth=AuthConfig(user="planner", password="plannerpw")), "member")
        ok.session.close()
        with pytest.raises(BusStartError, match="refused this session") as e:
            join(BusConfig(hub=hub.hub, mode="client", listen=[], connect_timeout_s=1.0,
                           auth=AuthConfig(user="planner", password="wrong")), "member")
        assert "wrong" not in str(e.value).replace("wrong user", "")
    finally:
        hub.session.close()


def test_auto_first_binds_the_hub_and_the_rest_join_even_when_started_together(private_hub):
    """Eight processes' worth of joins at the same moment on one free endpoint: one hub, seven members."""
    endpoint = private_hub.hub
    private_hub.session.close()   # a port that was just bound and released: free, and chosen by the kernel
    cfg = BusConfig(robot="test", hub=endpoint)
    barrier = threading.Barrier(8)
    joined, errors = [], []

    def one():
        barrier.wait()
        try:
            joined.append(join(cfg, "auto"))
        except Exception as e:  # noqa: BLE001
            errors.append(e)

    threads = [threading.Thread(target=one) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(30)
    try:
        assert not errors
        assert sorted(j.role for j in joined) == ["hub"] + ["member"] * 7
    finally:
        for j in joined:
            j.session.close()


def test_run_role_takes_the_configured_hub_when_free_else_a_private_one(private_hub):
    taken = join(BusConfig(hub=private_hub.hub), "run")     # the configured hub is taken: private
    try:
        assert taken.role == "hub" and taken.hub != private_hub.hub
    finally:
        taken.session.close()
    endpoint = private_hub.hub
    private_hub.session.close()
    free = join(BusConfig(hub=endpoint), "run")
    try:
        assert free.hub == endpoint
    finally:
        free.session.close()


def test_a_node_that_cannot_join_reports_why_at_once(private_hub):
    node = Node("drivers", BusConfig(robot="test", hub=private_hub.hub), role="hub")
    t0 = time.monotonic()
    node.run_in_thread()
    assert node.ready.wait(5) and time.monotonic() - t0 < 2.0
    assert "cannot listen on" in node.error and private_hub.hub in node.error and "\n" not in node.error
    node.close()


def test_nodes_announce_themselves_and_a_private_node_updates_its_hub():
    hub = Node("drivers", BusConfig(robot="lv", hub="tcp/127.0.0.1:0"), role="private").open()
    try:
        assert not hub.bus.hub.endswith(":0")
        with Node("pipeline", hub.bus, role="member") as other:
            pub = hub.publisher(topics.ARM_JOINT_STATE)
            got = []
            other.subscribe(topics.ARM_JOINT_STATE, got.append)
            deadline = time.monotonic() + 5
            while not got and time.monotonic() < deadline:
                pub.put(JointState(stamp_ns=1))
                time.sleep(0.05)
            assert got
            assert alive_nodes(other.session, "lv") == ["drivers", "pipeline"]
            assert alive_nodes(other.session, "lv", "drivers") == ["drivers"]
    finally:
        hub.close()


def test_members_keep_talking_when_the_hub_process_leaves(private_hub):
    """Members also meet directly (gossip over their own loopback listeners): the hub can be any process,
    e.g. a viewer that is closed before the run ends."""
    cfg = BusConfig(robot="mesh", hub=private_hub.hub)
    with Node("drivers", cfg) as a, Node("pipeline", cfg) as b:
        got = []
        b.subscribe(topics.ARM_JOINT_STATE, got.append)
        pub = a.publisher(topics.ARM_JOINT_STATE)

        def delivered(seq: int) -> bool:
            deadline = time.monotonic() + 10
            while time.monotonic() < deadline:
                pub.put(JointState(seq=seq))
                time.sleep(0.05)
                if any(m.seq == seq for m in got):
                    return True
            return False

        assert delivered(1)
        deadline = time.monotonic() + 10          # the direct link between the members is up
        while b.session.info.zid() not in a.session.info.peers_zid() or len(a.session.info.peers_zid()) < 2:
            assert time.monotonic() < deadline, "the members never met directly"
            time.sleep(0.05)
        private_hub.session.close()
        assert delivered(2), "no message after the hub left"
