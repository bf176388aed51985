"""ROS 2 actions over rmw_zenoh (an action client and a small action server), e.g. Nav2's `navigate_to_pose`.

ROS 2 has no action at the RMW level (rmw_zenoh `docs/design.md` "Actions": "actions are composed of several
services and pub/sub"); rcl_action builds one action `<name>` of type `pkg/action/Name` from (names from
rcl_action's `names.c`, types from rosidl's action definition, QoS from rcl_action's defaults):

| entity | name | type (DDS name in keys and tokens) | QoS |
|---|---|---|---|
| service | `<name>/_action/send_goal` | `pkg/action/Name_SendGoal` (`pkg::action::dds_::Name_SendGoal_`) | services default |
| service | `<name>/_action/cancel_goal` | `action_msgs/srv/CancelGoal` (`action_msgs::srv::dds_::CancelGoal_`) | services default |
| service | `<name>/_action/get_result` | `pkg/action/Name_GetResult` (`pkg::action::dds_::Name_GetResult_`) | services default |
| topic | `<name>/_action/feedback` | `pkg/action/Name_FeedbackMessage` | reliable, volatile, 10 |
| topic | `<name>/_action/status` | `action_msgs/msg/GoalStatusArray` | reliable, transient local, 1 |

Services map to Zenoh queries as in bus/ros2/services.py (SC/SS tokens), topics as in node.py (MP/MS tokens).
The generated messages: `Name_SendGoal_Request {unique_identifier_msgs/UUID goal_id, Name_Goal goal}`,
`Name_SendGoal_Response {bool accepted, builtin_interfaces/Time stamp}`, `Name_GetResult_Request {UUID goal_id}`,
`Name_GetResult_Response {int8 status, Name_Result result}`, `Name_FeedbackMessage {UUID goal_id, Name_Feedback
feedback}`; `action_msgs/srv/CancelGoal_Request {action_msgs/GoalInfo goal_info}` and `_Response {int8
return_code, action_msgs/GoalInfo[] goals_canceling}`.

Type hashes: a service's RIHS01 is that of the service type description (fields `request_message`,
`response_message`, `event_message`), with `Name_Event {service_msgs/ServiceEventInfo info, Request[<=1]
request, Response[<=1] response}` (rosidl's Service definition, Jazzy and later). rosbags' stores declare
ServiceEventInfo's `client_gid` as `char[16]`, whose type id (13) gives a hash no ROS 2 node announces;
rosidl turns a .msg `char` into `uint8`, so the hashes here are computed with `uint8[16]` (checked against
published Fibonacci hashes: tests/bus/test_ros2_actions.py). On Humble every hash chunk is
`TypeHashNotSupported` (types.HUMBLE_TYPE_HASH).

Action definitions known here: nav2_msgs/action/NavigateToPose (Nav2's jazzy/kilted and humble branches) and
example_interfaces/action/Fibonacci (the hash check); `register_action` adds others.
"""
from __future__ import annotations

import functools
import logging
import threading
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from bus.ros2 import types
from bus.ros2.names import DEFAULT_QOS, QoS
from bus.ros2.services import (SERVICES_QOS, PendingCall, RequestInfo, Responder, ServiceClient, ServiceError,
                               ServiceServer, ServiceTypes)

log = logging.getLogger(__name__)

STATUS_QOS = QoS(durability="transient_local", depth=1)   # rcl_action_qos_profile_status_default
FEEDBACK_QOS = DEFAULT_QOS

# action_msgs/msg/GoalStatus
STATUS_UNKNOWN, STATUS_ACCEPTED, STATUS_EXECUTING, STATUS_CANCELING = 0, 1, 2, 3
STATUS_SUCCEEDED, STATUS_CANCELED, STATUS_ABORTED = 4, 5, 6
TERMINAL = (STATUS_SUCCEEDED, STATUS_CANCELED, STATUS_ABORTED)
STATUS_NAMES = {0: "UNKNOWN", 1: "ACCEPTED", 2: "EXECUTING", 3: "CANCELING", 4: "SUCCEEDED", 5: "CANCELED",
                6: "ABORTED"}
# action_msgs/srv/CancelGoal_Response return codes
CANCEL_ERROR_NONE, CANCEL_ERROR_REJECTED, CANCEL_ERROR_UNKNOWN_GOAL_ID, CANCEL_ERROR_GOAL_TERMINATED = 0, 1, 2, 3

_NAV2_GOAL = "geometry_msgs/PoseStamped pose\nstring behavior_tree"
_NAV2_FEEDBACK = ("geometry_msgs/PoseStamped current_pose\nbuiltin_interfaces/Duration navigation_time\n"
                  "builtin_interfaces/Duration estimated_time_remaining\nint16 number_of_recoveries\n"
                  "float32 distance_remaining")
#: action type -> distro -> (goal, result, feedback) in .msg syntax (ros-navigation/navigation2 branches jazzy,
#: kilted: nav2_msgs/action/NavigateToPose.action; humble: its result is std_msgs/Empty)
ACTION_DEFINITIONS: dict[str, dict[str, tuple[str, str, str]]] = {
    "nav2_msgs/action/NavigateToPose": {
        "jazzy": (_NAV2_GOAL, "uint16 error_code\nstring error_msg", _NAV2_FEEDBACK),
        "kilted": (_NAV2_GOAL, "uint16 error_code\nstring error_msg", _NAV2_FEEDBACK),
        "humble": (_NAV2_GOAL, "std_msgs/Empty result", _NAV2_FEEDBACK),
    },
    "example_interfaces/action/Fibonacci": {
        d: ("int32 order", "int32[] sequence", "int32[] sequence") for d in types.DISTROS},
}
CANCEL_GOAL = "action_msgs/srv/CancelGoal"


def register_action(action_type: str, definitions: dict[str, tuple[str, str, str]]) -> None:
    """Make another action type known: distro -> (goal, result, feedback) .msg text."""
    ACTION_DEFINITIONS[action_type] = dict(definitions)


@dataclass(frozen=True)
class ActionTypes:
    """The message and service types of one action in one distribution (all registered in the distribution's
    typestore, so types.build/serialize/deserialize and node publishers/subscriptions take them)."""
    action_type: str
    goal: str
    result: str
    feedback: str
    send_goal: ServiceTypes
    get_result: ServiceTypes
    cancel_goal: ServiceTypes
    feedback_message: str
    status: str = "action_msgs/msg/GoalStatusArray"


def _fielddefs(action_type: str, distro: str) -> dict:
    """rosbags parse trees of every generated type of the action (and CancelGoal), with the service types'
    description structs (request_message, response_message, event_message) for the hashes."""
    from rosbags.typesys import get_types_from_msg
    from rosbags.typesys.base import Nodetype

    try:
        goal, result, feedback = ACTION_DEFINITIONS[action_type][distro]
    except KeyError:
        raise ValueError(f"unknown ROS action type {action_type!r} for {distro} (known: "
                         f"{', '.join(sorted(ACTION_DEFINITIONS))})") from None
    name = lambda t: (Nodetype.NAME, t)  # noqa: E731
    base = lambda t: (Nodetype.BASE, (t, 0))  # noqa: E731
    uuid_t, time_t = "unique_identifier_msgs/msg/UUID", "builtin_interfaces/msg/Time"
    a = action_type
    defs: dict = {}
    for suffix, text in (("_Goal", goal), ("_Result", result), ("_Feedback", feedback)):
        defs.update(get_types_from_msg(text, a + suffix))
    defs[f"{a}_SendGoal_Request"] = ([], [("goal_id", name(uuid_t)), ("goal", name(a + "_Goal"))])
    defs[f"{a}_SendGoal_Response"] = ([], [("accepted", base("bool")), ("stamp", name(time_t))])
    defs[f"{a}_GetResult_Request"] = ([], [("goal_id", name(uuid_t))])
    defs[f"{a}_GetResult_Response"] = ([], [("status", base("int8")), ("result", name(a + "_Result"))])
    defs[f"{a}_FeedbackMessage"] = ([], [("goal_id", name(uuid_t)), ("feedback", name(a + "_Feedback"))])
    c = CANCEL_GOAL
    defs[c + "_Request"] = ([], [("goal_info", name("action_msgs/msg/GoalInfo"))])
    defs[c + "_Response"] = ([], [("return_code", base("int8")),
                                  ("goals_canceling", (Nodetype.SEQUENCE, (name("action_msgs/msg/GoalInfo"), 0)))])
    if distro != "humble":      # Humble has no service event messages (and no hashes)
        for srv in (f"{a}_SendGoal", f"{a}_GetResult", c):
            defs[srv + "_Event"] = ([], [
                ("info", name("service_msgs/msg/ServiceEventInfo")),
                ("request", (Nodetype.SEQUENCE, (name(srv + "_Request"), 1))),
                ("response", (Nodetype.SEQUENCE, (name(srv + "_Response"), 1)))])
            defs[srv] = ([], [("request_message", name(srv + "_Request")),
                              ("response_message", name(srv + "_Response")),
                              ("event_message", name(srv + "_Event"))])
    return defs


@functools.cache
def _hash_store(distro: str):
    """A private typestore for service hashes: the distribution's, with ServiceEventInfo as rosidl generates it
    (client_gid uint8[16]; module docstring)."""
    from rosbags.typesys import Stores, get_typestore
    from rosbags.typesys.base import Nodetype
    store = get_typestore(getattr(Stores, f"ROS2_{distro.upper()}"))
    consts, fields = store.fielddefs["service_msgs/msg/ServiceEventInfo"]
    store.fielddefs["service_msgs/msg/ServiceEventInfo"] = (consts, [
        (n, (Nodetype.ARRAY, ((Nodetype.BASE, ("uint8", 0)), 16)) if n == "client_gid" else d) for n, d in fields])
    return store


@functools.cache
def action_types(action_type: str, distro: str = "jazzy") -> ActionTypes:
    """Register the action's types in the distribution's typestore and return their names and hashes."""
    defs = _fielddefs(action_type, distro)
    msgs = {k: v for k, v in defs.items() if not k.endswith(("_SendGoal", "_GetResult", "_Event"))
            and k != CANCEL_GOAL}
    types.typestore(distro).register(msgs)
    if distro == "humble":
        hash_of = lambda t: types.HUMBLE_TYPE_HASH  # noqa: E731
    else:
        hs = _hash_store(distro)
        hs.register({k: v for k, v in defs.items() if k not in hs.fielddefs})
        hash_of = hs.hash_rihs01
    a = action_type

    def srv(s: str) -> ServiceTypes:
        return ServiceTypes(s, s + "_Request", s + "_Response", hash_of(s))

    return ActionTypes(action_type=a, goal=a + "_Goal", result=a + "_Result", feedback=a + "_Feedback",
                       send_goal=srv(a + "_SendGoal"), get_result=srv(a + "_GetResult"), cancel_goal=srv(CANCEL_GOAL),
                       feedback_message=a + "_FeedbackMessage")


def new_goal_id() -> bytes:
    """A random 16-byte goal id (unique_identifier_msgs/UUID, as rclcpp's action client makes one)."""
    return uuid.uuid4().bytes


def _uuid(goal_id: bytes) -> dict:
    return {"uuid": bytes(goal_id)}


def _stamp(ns: int) -> dict:
    return {"sec": int(ns // 1_000_000_000), "nanosec": int(ns % 1_000_000_000)}


# ---------------------------------------------------------------------------------------------- client
@dataclass
class GoalHandle:
    """One goal sent by an ActionClient: its id, whether the server accepted it (and when), the newest feedback
    message's `feedback` (None before the first) and the newest status the server published."""
    goal_id: bytes
    accepted: bool
    stamp_ns: int
    feedback: Any = None
    feedback_count: int = 0
    status: int = STATUS_UNKNOWN
    result_call: PendingCall | None = None

    @property
    def id_hex(self) -> str:
        return self.goal_id.hex()


class ActionClient:
    """The client side of a ROS 2 action `name` (relative names go under the node's namespace) of `action_type`.

    `send_goal(goal, timeout_s)` -> GoalHandle (accepted or not); `request_result(handle, timeout_s)` starts the
    get_result call (the server answers when the goal ends; poll `handle.result_call`); `cancel(handle,
    timeout_s)` -> the CancelGoal response. Every call has a deadline. Feedback and status update the handles
    (and call `on_feedback(handle, feedback)`, on Zenoh's thread)."""

    def __init__(self, node: Any, name: str, action_type: str,
                 on_feedback: Callable[[GoalHandle, Any], None] | None = None):
        self.node = node
        self.types = t = action_types(action_type, node.ctx.cfg.distro)
        self.name = name.rstrip("/")
        self.on_feedback = on_feedback
        self._goals: dict[bytes, GoalHandle] = {}
        self._lock = threading.Lock()
        base = self.name + "/_action/"
        self.send_goal_client = ServiceClient(node, base + "send_goal", t.send_goal)
        self.cancel_client = ServiceClient(node, base + "cancel_goal", t.cancel_goal)
        self.get_result_client = ServiceClient(node, base + "get_result", t.get_result)
        self.feedback_sub = node.subscription(base + "feedback", t.feedback_message, self._on_feedback, FEEDBACK_QOS)
        self.status_sub = node.subscription(base + "status", t.status, self._on_status, STATUS_QOS)

    def server_ready(self) -> bool:
        """The action's three services are in the ROS graph (a server runs)."""
        return all(c.server_count() > 0 for c in (self.send_goal_client, self.cancel_client, self.get_result_client))

    def wait_for_server(self, timeout_s: float) -> bool:
        end = time.monotonic() + timeout_s
        while not self.server_ready():
            if time.monotonic() >= end:
                return False
            time.sleep(0.02)
        return True

    def send_goal(self, goal: Any, timeout_s: float, goal_id: bytes | None = None) -> GoalHandle:
        """Send a goal (a rosbags message or a dict of `<action>_Goal`); ServiceError if no answer in time."""
        gid = goal_id or new_goal_id()
        handle = GoalHandle(goal_id=gid, accepted=False, stamp_ns=0)
        with self._lock:   # registered first: feedback may come before the response
            self._goals[gid] = handle
        try:
            resp = self.send_goal_client.call({"goal_id": _uuid(gid), "goal": goal}, timeout_s)
        except BaseException:
            with self._lock:
                self._goals.pop(gid, None)
            raise
        handle.accepted = bool(resp.accepted)
        handle.stamp_ns = int(resp.stamp.sec) * 1_000_000_000 + int(resp.stamp.nanosec)
        if not handle.accepted:
            with self._lock:
                self._goals.pop(gid, None)
        return handle

    def request_result(self, handle: GoalHandle, timeout_s: float) -> PendingCall:
        """Start get_result for an accepted goal; the response (`status`, `result`) comes when the goal ends."""
        handle.result_call = self.get_result_client.call_async({"goal_id": _uuid(handle.goal_id)}, timeout_s)
        return handle.result_call

    def cancel(self, handle: GoalHandle, timeout_s: float) -> Any:
        """Ask the server to cancel the goal; returns the CancelGoal response (return_code, goals_canceling)."""
        return self.cancel_client.call({"goal_info": {"goal_id": _uuid(handle.goal_id)}}, timeout_s)

    def forget(self, handle: GoalHandle) -> None:
        with self._lock:
            self._goals.pop(handle.goal_id, None)

    def _on_feedback(self, msg: Any, info: Any) -> None:
        with self._lock:
            h = self._goals.get(bytes(msg.goal_id.uuid))
        if h is None:
            return
        h.feedback = msg.feedback
        h.feedback_count += 1
        if self.on_feedback is not None:
            self.on_feedback(h, msg.feedback)

    def _on_status(self, msg: Any, info: Any) -> None:
        with self._lock:
            for st in msg.status_list:
                h = self._goals.get(bytes(st.goal_info.goal_id.uuid))
                if h is not None:
                    h.status = int(st.status)

    def close(self) -> None:
        for e in (self.send_goal_client, self.cancel_client, self.get_result_client, self.feedback_sub,
                  self.status_sub):
            e.close()


# ---------------------------------------------------------------------------------------------- server
@dataclass
class ServerGoal:
    """A goal held by an ActionServer: id, the goal message, status, result fields once it ended."""
    goal_id: bytes
    goal: Any
    accepted_ns: int
    status: int = STATUS_ACCEPTED
    result: dict | None = None
    waiting: list[Responder] = field(default_factory=list)


class ActionServer:
    """The server side of a ROS 2 action (for the SIMULATED platforms in mocks/): `on_goal(goal_id, goal) ->
    bool` accepts or rejects (then the owner runs the goal and calls `publish_feedback`, `finish`);
    `on_cancel(goal_id) -> bool` accepts a cancel request (the owner then ends the goal with STATUS_CANCELED).
    Status (GoalStatusArray) is published on every change; get_result is answered when the goal ends."""

    def __init__(self, node: Any, name: str, action_type: str, on_goal: Callable[[bytes, Any], bool],
                 on_cancel: Callable[[bytes], bool]):
        self.node, self.on_goal, self.on_cancel = node, on_goal, on_cancel
        self.types = t = action_types(action_type, node.ctx.cfg.distro)
        self.name = name.rstrip("/")
        self.goals: dict[bytes, ServerGoal] = {}
        self._lock = threading.RLock()
        base = self.name + "/_action/"
        self.feedback_pub = node.publisher(base + "feedback", t.feedback_message, FEEDBACK_QOS)
        self.status_pub = node.publisher(base + "status", t.status, STATUS_QOS)
        self.send_goal_server = ServiceServer(node, base + "send_goal", t.send_goal, self._on_send_goal)
        self.cancel_server = ServiceServer(node, base + "cancel_goal", t.cancel_goal, self._on_cancel)
        self.get_result_server = ServiceServer(node, base + "get_result", t.get_result, self._on_get_result)

    def _on_send_goal(self, req: Any, info: RequestInfo, responder: Responder) -> dict:
        gid = bytes(req.goal_id.uuid)
        now = time.time_ns()
        accepted = bool(self.on_goal(gid, req.goal))
        if accepted:
            with self._lock:
                self.goals[gid] = ServerGoal(gid, req.goal, now)
            self._publish_status()
        return {"accepted": accepted, "stamp": _stamp(now)}

    def _on_cancel(self, req: Any, info: RequestInfo, responder: Responder) -> dict:
        gid = bytes(req.goal_info.goal_id.uuid)
        with self._lock:
            g = self.goals.get(gid)
            if g is None:
                return {"return_code": CANCEL_ERROR_UNKNOWN_GOAL_ID}
            if g.status in TERMINAL:
                return {"return_code": CANCEL_ERROR_GOAL_TERMINATED}
        if not self.on_cancel(gid):
            return {"return_code": CANCEL_ERROR_REJECTED}
        with self._lock:
            if g.status not in TERMINAL:
                g.status = STATUS_CANCELING
        self._publish_status()
        return {"return_code": CANCEL_ERROR_NONE,
                "goals_canceling": [{"goal_id": _uuid(gid), "stamp": _stamp(g.accepted_ns)}]}

    def _on_get_result(self, req: Any, info: RequestInfo, responder: Responder) -> dict | None:
        gid = bytes(req.goal_id.uuid)
        with self._lock:
            g = self.goals.get(gid)
            if g is None:
                return {"status": STATUS_UNKNOWN}
            if g.status not in TERMINAL:
                g.waiting.append(responder)
                return None
            return {"status": g.status, "result": g.result or {}}

    def set_executing(self, goal_id: bytes) -> None:
        with self._lock:
            g = self.goals[goal_id]
            if g.status == STATUS_ACCEPTED:
                g.status = STATUS_EXECUTING
        self._publish_status()

    def publish_feedback(self, goal_id: bytes, feedback: dict) -> None:
        self.feedback_pub.publish({"goal_id": _uuid(goal_id), "feedback": feedback})

    def finish(self, goal_id: bytes, status: int, result: dict | None = None) -> None:
        """End a goal: SUCCEEDED, CANCELED or ABORTED, with its result fields; answers waiting get_result calls."""
        if status not in TERMINAL:
            raise ValueError(f"finish: status must be SUCCEEDED, CANCELED or ABORTED, got {status}")
        with self._lock:
            g = self.goals[goal_id]
            g.status, g.result = status, dict(result or {})
            waiting, g.waiting = g.waiting, []
        self._publish_status()
        for r in waiting:
            try:
                r.reply({"status": status, "result": g.result})
            except Exception:  # noqa: BLE001 - the client may be gone
                log.debug("ros2: %s: get_result reply failed", self.name, exc_info=True)

    def _publish_status(self) -> None:
        with self._lock:
            lst = [{"goal_info": {"goal_id": _uuid(g.goal_id), "stamp": _stamp(g.accepted_ns)}, "status": g.status}
                   for g in self.goals.values()]
        self.status_pub.publish({"status_list": lst})

    def close(self) -> None:
        with self._lock:
            waiting = [r for g in self.goals.values() for r in g.waiting]
        for r in waiting:
            r.drop()
        for e in (self.send_goal_server, self.cancel_server, self.get_result_server, self.feedback_pub,
                  self.status_pub):
            e.close()


__all__ = ["ACTION_DEFINITIONS", "ActionClient", "ActionServer", "ActionTypes", "GoalHandle", "ServerGoal",
           "ServiceError", "STATUS_NAMES", "action_types", "new_goal_id", "register_action", "SERVICES_QOS"]
