"""ROS 2 services over rmw_zenoh: a service client is a Zenoh querier, a service server a Zenoh queryable.

As rmw_zenoh_cpp does it (ros2/rmw_zenoh `docs/design.md` "Service Clients" / "Service Servers", and
`rmw_zenoh_cpp/src/detail/rmw_client_data.cpp`, `rmw_service_data.cpp`):

- key expression: `<domain>/<service name without leading slash>/<service type>/<type hash>`, where the
  service type is the request's DDS type name without its `Request_` suffix
  (`nav2_msgs::action::dds_::NavigateToPose_SendGoal_`) and the hash the service's RIHS01 (not the request's);
  the same type name and hash go in the `SC` (client) / `SS` (server) liveliness token.
- a request is a query (target ALL_COMPLETE, consolidation NONE; the server's queryable is `complete`) whose
  payload is the CDR request and whose attachment is (sequence number from 1 per client, source timestamp,
  the client's GID); the server replies on its own key expression with the CDR response and an attachment
  carrying the request's sequence number and the client's GID back, so the client matches reply to request.
- a request that reaches no server ends at once (the query closes with no reply); one that a server never
  answers ends at the caller's deadline (every call here has one).

Callbacks (server handlers) run on Zenoh's thread: answer at once, or keep the `Responder` and answer later
(an action's get_result does) from any thread.
"""
from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import zenoh

from bus.ros2 import attachment, names, types
from bus.ros2.names import DEFAULT_QOS, QoS

log = logging.getLogger(__name__)

SERVICES_QOS = QoS()    # rmw_qos_profile_services_default: reliable, volatile, keep last 10


class ServiceError(RuntimeError):
    """A service call that got no usable response (no server, deadline passed, an error reply, bad bytes)."""


@dataclass(frozen=True)
class ServiceTypes:
    """A service's names: `service_type` (e.g. `nav2_msgs/action/NavigateToPose_SendGoal`, whose DDS name goes in
    keys and tokens), its request and response message types (registered in the distribution's typestore) and
    the hash chunk rmw_zenoh announces (RIHS01 of the service type, or Humble's placeholder)."""
    service_type: str
    request_type: str
    response_type: str
    type_hash: str


class _ServiceEntity:
    kind = ""

    def __init__(self, node: Any, name: str, st: ServiceTypes, qos: QoS):
        ctx = node.ctx
        self.node, self.types, self.qos = node, st, qos
        self.distro = ctx.cfg.distro
        self.name = names.resolve_topic(name, node.namespace)
        self.key_expr = names.topic_keyexpr(ctx.domain_id, self.name, st.service_type, st.type_hash)
        self.id = ctx.next_id()
        self.token_key = names.entity_token(self.kind, ctx.domain_id, ctx.zid, node.id, self.id, node.namespace,
                                            node.name, self.name, st.service_type, st.type_hash, qos, node.enclave)
        self.gid = names.gid(self.token_key)
        self._closed = False
        self._token = ctx.session.liveliness().declare_token(self.token_key)
        node._entities.append(self)     # node.close() closes it with the node's publishers and subscriptions

    def server_count(self) -> int:
        """Servers (`SS`) of this service name and type in the ROS graph."""
        return self.node.ctx.count(names.SERVICE, self.name, self.types.service_type)

    def _undeclare(self, *objs: Any) -> None:
        for o in objs:
            try:
                o.undeclare()
            except zenoh.ZError:
                pass


class PendingCall:
    """A request in flight: `poll()` (never blocks) or `result(timeout_s)`; `done` once answered or failed."""

    def __init__(self, client: "ServiceClient", seq: int, handler: Any, deadline: float):
        self.client, self.sequence_number = client, seq
        self._handler, self._deadline = handler, deadline
        self._response: Any = None
        self._error: str = ""
        self.done = False

    def poll(self) -> Any:
        """The response if it has come (decoded), else None; raises ServiceError once the call has failed."""
        while not self.done:
            try:
                reply = self._handler.try_recv()
            except zenoh.ZError:    # the query ended with no (more) replies: no server, or its deadline
                self._fail(f"no response within {self.client.last_timeout_s:g} s" if time.monotonic()
                           >= self._deadline - 0.05 else "no server answered")
                break
            if reply is None:
                return None
            self._take(reply)
        if self._error:
            raise ServiceError(f"{self.client.name}: {self._error}")
        return self._response

    def result(self, timeout_s: float) -> Any:
        """Wait up to `timeout_s` (and never past the call's own deadline) for the response."""
        end = min(time.monotonic() + timeout_s, self._deadline)
        while True:
            r = self.poll()
            if r is not None:
                return r
            if time.monotonic() >= end:
                raise ServiceError(f"{self.client.name}: no response within {timeout_s:g} s")
            time.sleep(0.005)

    def _fail(self, message: str) -> None:
        self.done, self._error = True, message

    def _take(self, reply: Any) -> None:
        if reply.ok is None:
            self._fail(f"error reply: {reply.err.payload.to_string() if reply.err is not None else '?'}")
            return
        sample = reply.ok
        try:
            att = attachment.decode(sample.attachment.to_bytes()) if sample.attachment is not None else None
        except ValueError:
            att = None
        if att is None or att.sequence_number != self.sequence_number or att.gid != self.client.gid:
            log.debug("ros2: %s: a reply for another request ignored", self.client.name)
            return
        try:
            self._response = types.deserialize(self.client.types.response_type, sample.payload.to_bytes(),
                                               self.client.distro)
        except Exception:  # noqa: BLE001 - bad bytes from the network: a failed call, not a dead thread
            self._fail(f"a response that does not decode as {self.client.types.response_type}")
            return
        self.done = True


class ServiceClient(_ServiceEntity):
    """Calls a ROS 2 service (module docstring). `call(request, timeout_s)` blocks; `call_async` returns a
    PendingCall. Requests are rosbags messages or dicts (types.build)."""
    kind = names.CLIENT

    def __init__(self, node: Any, name: str, st: ServiceTypes, qos: QoS = SERVICES_QOS):
        super().__init__(node, name, st, qos)
        self._seq = 0
        self._lock = threading.Lock()
        self.last_timeout_s = 0.0

    def call_async(self, request: Any, timeout_s: float) -> PendingCall:
        if not timeout_s > 0:
            raise ValueError(f"{self.name}: a service call needs a deadline > 0 s, got {timeout_s}")
        payload = types.serialize(self.types.request_type, request, self.distro)
        with self._lock:
            self._seq += 1
            seq = self._seq
        self.last_timeout_s = timeout_s
        handler = self.node.ctx.session.get(
            self.key_expr, payload=bytes(payload), attachment=attachment.encode(seq, time.time_ns(), self.gid),
            target=zenoh.QueryTarget.ALL_COMPLETE, consolidation=zenoh.ConsolidationMode.NONE, timeout=timeout_s)
        return PendingCall(self, seq, handler, time.monotonic() + timeout_s)

    def call(self, request: Any, timeout_s: float) -> Any:
        """Send `request` and wait at most `timeout_s` for the response; ServiceError otherwise."""
        return self.call_async(request, timeout_s).result(timeout_s)

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._undeclare(self._token)


@dataclass(frozen=True)
class RequestInfo:
    """What came with a request: the client's sequence number, source timestamp (ns) and GID."""
    sequence_number: int
    source_timestamp_ns: int
    client_gid: bytes


class Responder:
    """Answers one request, once, now or later, from any thread."""

    def __init__(self, server: "ServiceServer", query: Any, info: RequestInfo):
        self._server, self._query, self.info = server, query, info
        self._lock = threading.Lock()
        self.answered = False

    def reply(self, response: Any) -> None:
        with self._lock:
            if self.answered:
                return
            self.answered = True
            data = types.serialize(self._server.types.response_type, response, self._server.distro)
            try:
                self._query.reply(self._server.key_expr, bytes(data),
                                  attachment=attachment.encode(self.info.sequence_number, time.time_ns(),
                                                               self.info.client_gid))
            finally:
                self._query.drop()

    def drop(self) -> None:
        """Finish the query without a response (the client sees its call fail)."""
        with self._lock:
            if not self.answered:
                self.answered = True
                self._query.drop()


class ServiceServer(_ServiceEntity):
    """Serves a ROS 2 service: `handler(request, info, responder)` returns the response (sent at once) or None
    (it keeps `responder` and calls `responder.reply(response)` later). Requests without an rmw_zenoh
    attachment or that do not decode are dropped (counted in `dropped`), as rmw_zenoh drops them."""
    kind = names.SERVICE

    def __init__(self, node: Any, name: str, st: ServiceTypes,
                 handler: Callable[[Any, RequestInfo, Responder], Any], qos: QoS = SERVICES_QOS):
        self.handler = handler
        self.dropped = 0
        self.requests = 0
        super().__init__(node, name, st, qos)
        self._qable = node.ctx.session.declare_queryable(self.key_expr, self._on_query, complete=True)

    def _on_query(self, query: Any) -> None:
        try:
            att = attachment.decode(query.attachment.to_bytes()) if query.attachment is not None else None
            req = types.deserialize(self.types.request_type, query.payload.to_bytes(), self.distro) \
                if att is not None and query.payload is not None else None
        except Exception:  # noqa: BLE001 - malformed bytes from the network
            att = req = None
        if att is None or req is None:
            self.dropped += 1
            query.drop()
            return
        self.requests += 1
        responder = Responder(self, query, RequestInfo(att.sequence_number, att.source_timestamp_ns, att.gid))
        try:
            response = self.handler(req, responder.info, responder)
        except Exception:  # noqa: BLE001
            log.exception("ros2: %s: service handler failed", self.name)
            responder.drop()
            return
        if response is not None:
            responder.reply(response)

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._undeclare(self._token, self._qable)


__all__ = ["DEFAULT_QOS", "SERVICES_QOS", "PendingCall", "RequestInfo", "Responder", "ServiceClient",
           "ServiceError", "ServiceServer", "ServiceTypes"]
