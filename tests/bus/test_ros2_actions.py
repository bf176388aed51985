"""bus.ros2 services and actions: type hashes against values published by other rmw_zenoh implementations, an
action round trip (goal, feedback, status, result, cancel, reject) over real Zenoh sessions on loopback, and
our client's wire format against the independent peer's service server (tests/bus/ros2_peer.py)."""
from __future__ import annotations

import time

import pytest

from bus.ros2 import Ros2Config, Ros2Context, names, types
from bus.ros2 import actions
from bus.ros2.services import ServiceClient, ServiceError
from tests.conftest import unique_loopback_hub

WAIT_S = 10.0
NAV = "nav2_msgs/action/NavigateToPose"

# Jazzy RIHS01 hashes of example_interfaces/action/Fibonacci's entities as another rmw_zenoh implementation's
# golden tests publish them (not computed by our code)
FIBONACCI = {"send_goal": "RIHS01_d1a57fb2a4afe8c21e34fb10db206f16ce6729b28531141472df92277c55b557",
             "get_result": "RIHS01_1b0de0d5d29dc955d92f546706568428632771db13ec84c15ec1c1a59f424a57",
             "cancel_goal": "RIHS01_573d8b0a534451d7bc2ac8c5ffde8ac14b8593b7001175d0cd6516dcbeb8689a",
             "feedback": "RIHS01_c1de71afd52e49a89c53d8262366884185bc0a02f78ce051c4e46b0a7fe59bb2",
             "status": "RIHS01_6c1684b00f177d37438febe6e709fc4e2b0d4248dca4854946f9ed8b30cda83e"}


def test_action_type_hashes_match_published_values():
    t = actions.action_types("example_interfaces/action/Fibonacci")
    got = {"send_goal": t.send_goal.type_hash, "get_result": t.get_result.type_hash,
           "cancel_goal": t.cancel_goal.type_hash, "feedback": types.type_hash(t.feedback_message),
           "status": types.type_hash(t.status)}
    assert got == FIBONACCI
    nav = actions.action_types(NAV)
    assert names.dds_type_name(nav.send_goal.service_type) == "nav2_msgs::action::dds_::NavigateToPose_SendGoal_"
    assert nav.cancel_goal.type_hash == FIBONACCI["cancel_goal"]          # one CancelGoal for every action
    assert nav.send_goal.type_hash.startswith("RIHS01_") and nav.send_goal.type_hash != t.send_goal.type_hash
    humble = actions.action_types(NAV, "humble")
    assert {humble.send_goal.type_hash, humble.get_result.type_hash} == {types.HUMBLE_TYPE_HASH}
    with pytest.raises(ValueError, match="unknown ROS action type"):
        actions.action_types("nav2_msgs/action/Nope")


@pytest.fixture(scope="module")
def pair():
    ep = unique_loopback_hub(17448)
    a = Ros2Context(Ros2Config(router="", listen=[ep], router_check_attempts=-1, shared_memory=False))
    b = Ros2Context(Ros2Config(router="", connect=[ep], router_check_attempts=-1, shared_memory=False))
    yield a, b, ep
    b.close()
    a.close()


def _until(cond, what="condition"):
    deadline = time.monotonic() + WAIT_S
    while not cond():
        assert time.monotonic() < deadline, f"{what} not met within {WAIT_S} s"
        time.sleep(0.01)


def test_action_round_trip_feedback_result_cancel_reject(pair):
    a, b, _ = pair
    cancels = []
    server_node, client_node = a.node("nav_server", "/r1"), b.node("nav_client", "/r1")
    server = actions.ActionServer(server_node, "navigate_to_pose", NAV,
                                  on_goal=lambda gid, goal: goal.pose.pose.position.x >= 0,
                                  on_cancel=lambda gid: cancels.append(gid) or True)
    client = actions.ActionClient(client_node, "navigate_to_pose", NAV)
    try:
        assert client.wait_for_server(WAIT_S)
        # the client's entities, as rmw_zenoh names them, in the graph
        sc = (f"/SC/%/%r1/nav_client/%r1%navigate_to_pose%_action%send_goal/"
              f"nav2_msgs::action::dds_::NavigateToPose_SendGoal_/{client.types.send_goal.type_hash}/")
        _until(lambda: any(sc in k for k in a.graph()), "the client's send_goal SC token")
        _until(lambda: a.count(names.SUBSCRIPTION, "/r1/navigate_to_pose/_action/status",
                               "action_msgs/msg/GoalStatusArray") == 1, "the client's status subscription token")
        h = client.send_goal({"pose": {"header": {"frame_id": "map"}, "pose": {"position": {"x": 1.5}}}}, 5.0)
        assert h.accepted and h.stamp_ns > 0 and h.goal_id in server.goals
        assert server.goals[h.goal_id].goal.pose.pose.position.x == 1.5
        call = client.request_result(h, 20.0)
        server.set_executing(h.goal_id)
        _until(lambda: h.status == actions.STATUS_EXECUTING, "EXECUTING status")
        server.publish_feedback(h.goal_id, {"distance_remaining": 0.75})
        _until(lambda: h.feedback is not None, "feedback")
        assert h.feedback.distance_remaining == pytest.approx(0.75)
        assert call.poll() is None                                   # the result waits for the goal's end
        resp = client.cancel(h, 5.0)
        assert resp.return_code == actions.CANCEL_ERROR_NONE and cancels == [h.goal_id]
        assert bytes(resp.goals_canceling[0].goal_id.uuid) == h.goal_id
        server.finish(h.goal_id, actions.STATUS_CANCELED, {"error_code": 0, "error_msg": "canceled"})
        res = call.result(5.0)
        assert res.status == actions.STATUS_CANCELED and res.result.error_msg == "canceled"
        _until(lambda: h.status == actions.STATUS_CANCELED, "CANCELED status")
        assert client.cancel(h, 5.0).return_code == actions.CANCEL_ERROR_GOAL_TERMINATED
        # a rejected goal, and an unknown one
        assert not client.send_goal({"pose": {"pose": {"position": {"x": -1.0}}}}, 5.0).accepted
        unknown = actions.GoalHandle(goal_id=actions.new_goal_id(), accepted=True, stamp_ns=0)
        assert client.cancel(unknown, 5.0).return_code == actions.CANCEL_ERROR_UNKNOWN_GOAL_ID
    finally:
        client.close()
        server.close()


def test_a_call_without_server_fails_at_once_and_every_call_has_a_deadline(pair):
    _, b, _ = pair
    node = b.node("lonely")
    c = ServiceClient(node, "nobody/_action/send_goal", actions.action_types(NAV).send_goal)
    t0 = time.monotonic()
    with pytest.raises(ServiceError, match="no server answered"):
        c.call({"goal_id": {"uuid": bytes(16)}}, 5.0)
    assert time.monotonic() - t0 < 5.0
    with pytest.raises(ValueError, match="deadline"):
        c.call_async({}, 0.0)
    c.close()


def test_client_wire_format_against_the_independent_peer(pair):
    """The peer (written from rmw_zenoh's design document) serves send_goal with its own rosbags types: it
    receives our query on `<domain>/<ns>/navigate_to_pose/_action/send_goal/<type>/<hash>`, with the
    (sequence number, timestamp, GID) attachment zenoh-ext deserializes and a CDR request its own
    definitions decode; our client takes its reply (matched by sequence number and GID)."""
    from tests.bus.ros2_peer import Ros2Peer
    _, b, ep = pair
    nav = "nav2_msgs/action/NavigateToPose"
    with Ros2Peer([ep]) as peer:
        peer.register_msg(f"{nav}_Goal", "geometry_msgs/PoseStamped pose\nstring behavior_tree")
        peer.register_msg(f"{nav}_SendGoal_Request", f"unique_identifier_msgs/UUID goal_id\n{nav}_Goal goal")
        peer.register_msg(f"{nav}_SendGoal_Response", "bool accepted\nbuiltin_interfaces/Time stamp")
        T = peer.store.types

        def accept(req, seq, gid, key):
            return T[f"{nav}_SendGoal_Response"](accepted=True, stamp=T["builtin_interfaces/msg/Time"](
                sec=42, nanosec=7))

        seen = peer.serve("/a200_0000/navigate_to_pose/_action/send_goal",
                          "nav2_msgs::action::dds_::NavigateToPose_SendGoal_", accept, f"{nav}_SendGoal_Response")
        client = actions.ActionClient(b.node("blightscout_base", "a200_0000"), "navigate_to_pose", nav)
        try:
            peer.wait_graph(lambda g: any(e.kind == "SC" and e.node == "blightscout_base"
                                          and e.topic == "/a200_0000/navigate_to_pose/_action/send_goal" for e in g))
            _until(lambda: client.send_goal_client.server_count() > 0, "the peer's SS token")
            h = client.send_goal({"pose": {"header": {"frame_id": "odom"}, "pose": {"position": {"x": 0.3}}},
                                  "behavior_tree": ""}, 5.0)
        finally:
            client.close()
    assert h.accepted and h.stamp_ns == 42 * 10**9 + 7
    (key, seq, ts, gid, req), = seen
    assert key == (f"0/a200_0000/navigate_to_pose/_action/send_goal/nav2_msgs::action::dds_::"
                   f"NavigateToPose_SendGoal_/{client.types.send_goal.type_hash}")
    assert seq == 1 and gid == client.send_goal_client.gid and abs(ts - time.time_ns()) < 60 * 10**9
    assert bytes(req.goal_id.uuid) == h.goal_id and req.goal.pose.pose.position.x == 0.3
    assert req.goal.pose.header.frame_id == "odom"
