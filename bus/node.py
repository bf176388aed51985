"""The node abstraction every process part builds on.

A node owns one Zenoh session and talks only through it: it publishes streams, subscribes to streams,
serves queries and makes requests, always with the message types of `bus.topics`. Subscription callbacks
and query handlers run on threads the node owns (one per subscription or queryable), never on Zenoh's own,
so a handler may block (an arm goal replies only when the motion ends) without stalling the bus.

The same node runs as a thread of one process (`run_in_thread`) or as its own process (`spawn_process`,
always the "spawn" start method: forking after a Zenoh session exists hangs the child). SIGINT/SIGTERM in
a node process set its stop event; `close()` undeclares everything and closes the session.

Joining the bus (`role`: hub, member, auto or private; see `bus.rendezvous`) is part of starting: a node
that cannot open its session sets `error` to one line naming the endpoint and the cause and sets `ready`,
so whoever waits for it learns why at once instead of after a timeout.
"""
from __future__ import annotations

import importlib
import logging
import multiprocessing
import signal
import threading
import sys
import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import zenoh
from google.protobuf.message import Message

from bus import codec, shm, taps
from bus.rendezvous import BusStartError, Joined, join
from bus.session import BusConfig
from bus.topics import PREFIX, Topic

log = logging.getLogger(__name__)


class BusTimeout(TimeoutError):
    """No reply to a request within its timeout: no serving node, or one that answered too late."""


# The error reply Zenoh itself delivers when a query reached a queryable that did not answer within the
# query's timeout (our handlers' error replies are "ExceptionType: message", never this).
ZENOH_QUERY_TIMEOUT = "Timeout"


class RemoteError(RuntimeError):
    """The serving node answered a request with an error."""


class RequestCancelled(RuntimeError):
    """A request given up before its reply because the caller's `cancel` event was set (a stop request)."""


def now_ns() -> int:
    return time.time_ns()


def alive_key(robot: str, node: str = "*", session_id: str = "*") -> str:
    """The liveliness token key of node `node` of `robot` in session `session_id` (`*`: any); one key per
    session, so that two nodes of one name (two drivers of one robot) are two tokens."""
    return f"{PREFIX}/{robot}/{node}/alive/{session_id}"


def alive_nodes(session: zenoh.Session, robot: str, node: str = "*", timeout_s: float = 1.0) -> list[str]:
    """Names of the nodes of `robot` alive on the bus now (liveliness tokens); `robot/node` when `robot` is
    a wildcard."""
    out = []
    for r in session.liveliness().get(alive_key(robot, node), timeout=timeout_s):
        if r.ok is not None:
            parts = str(r.ok.key_expr).split("/")
            out.append(parts[2] if "*" not in robot else f"{parts[1]}/{parts[2]}")
    return sorted(set(out))


class Publisher:
    """Publishes one topic's messages. Camera-sized streams drop under congestion; the rest block.

    reliable: block under congestion even on a newest-only topic (for messages that answered a request: a
    triggered capture's images must reach every subscriber, the recorder too; Zenoh drops a large message sent
    with DROP whenever its fragments cannot be queued within a few ms, eclipse-zenoh/zenoh#1835, #2587).
    shm_pool: the process's shared-memory pool (bus/shm.py): large payloads are put from it; None: never.
    A publisher of a topic is tapped (bus/taps.py): after each put, consumers in this process that asked for
    its key get the payload it put (the ROS 2 face beside the drivers); raw publishers (no topic) are not.

    A large payload (at least shm.THRESHOLD_BYTES) of a newest-only topic (camera frames: sent with DROP
    congestion control, a frame may be dropped anyway) is not put at all while no subscriber matches its key:
    Zenoh would copy it into a message for nobody (zenoh-python copies a `bytes` payload into its own buffer:
    ~0.1 ms for a 4.7 MB frame on an idle core, 0.5 ms on the busy 2-core VM, the largest cost left on the
    camera's thread while only the ROS 2 face, tapping it, takes the frames). The taps still get it, and it
    is counted in `unmatched`. Zenoh computes the matching status from the same routing tables a put is routed
    by (checked with Zenoh 1.10.2: a subscriber in the same session, another peer's, one found by gossip; the
    one known gap, eclipse-zenoh/zenoh#1605, was subscribers declared SessionLocal-only, which we never
    declare). Reliable publishers, small payloads and raw publishers (replay) always put."""

    def __init__(self, session: zenoh.Session, key: str, topic: Topic | None, type_name: str | None = None,
                 reliable: bool = False, shm_pool: shm.Pool | None = None):
        newest = (topic.newest_only if topic else False) and not reliable
        self.key = key
        self.topic = topic
        # the type name travels as the attachment; computed once per publisher
        self._attachment = (type_name or codec.type_name(topic.message_type)).encode() if (type_name or topic) else b""
        # no `express`: Zenoh sends at once when its queue is idle anyway, and batching keeps bursts fast
        self._pub = session.declare_publisher(
            key,
            congestion_control=zenoh.CongestionControl.DROP if newest else zenoh.CongestionControl.BLOCK,
            priority=zenoh.Priority.DATA if newest else zenoh.Priority.DATA_HIGH,
        )
        self.count = 0
        self.unmatched = 0          # large newest-only payloads not put: no subscriber matched (taps had them)
        self._skip_unmatched = newest
        self._shm = shm_pool
        self._taps = taps.PublisherTaps(key) if topic is not None else None
        if self._taps is not None:
            taps.publishing(key, True)

    def put(self, msg: Message) -> None:
        if self.topic is not None and not isinstance(msg, self.topic.message_type):
            raise TypeError(f"{self.key} carries {self.topic.message_type.DESCRIPTOR.full_name}, "
                            f"got {type(msg).DESCRIPTOR.full_name}")
        payload = msg.SerializeToString()
        shared = self._shared(payload)
        if shared is not None:
            self._pub.put(shared, attachment=self._attachment or codec.attachment_for(msg))
        self.count += 1
        if self._taps is not None:
            self._taps.call(payload, self._attachment.decode())

    def put_bytes(self, payload: bytes, type_name: str) -> None:
        """Publish already-encoded bytes (replay: the exact bytes that were recorded)."""
        shared = self._shared(payload)
        if shared is not None:
            self._pub.put(shared, attachment=self._attachment if type_name.encode() == self._attachment
                          else type_name.encode())
        self.count += 1
        if self._taps is not None:
            self._taps.call(payload, type_name)

    def _shared(self, payload: bytes):
        """What to put: a large payload from the shared-memory pool, unless no subscriber matches this key (then
        Zenoh delivers it to nobody: copying it into the pool first would be for nothing, e.g. camera frames
        while only the ROS 2 face, tapping this publisher, takes them); None: nothing to put (a large payload
        of a newest-only topic that nobody matches, see the class docstring)."""
        if len(payload) < shm.THRESHOLD_BYTES or (self._shm is None and not self._skip_unmatched):
            return payload
        if not self._pub.matching_status.matching:
            if self._skip_unmatched:
                self.unmatched += 1
                return None
            return payload
        if self._shm is None or len(payload) < self._shm.threshold:
            return payload
        return self._shm.payload(payload)

    @property
    def matching(self) -> bool:
        """Whether a subscriber of this key is known to Zenoh (routes may still be completing)."""
        return self._pub.matching_status.matching

    def undeclare(self) -> None:
        if self._taps is not None:
            taps.publishing(self.key, False)
            self._taps = None
        self._pub.undeclare()


class Node:
    """A part of the system with one Zenoh session. Subclass and override `setup`, `spin`, `teardown`."""

    def __init__(self, name: str, bus: BusConfig | None = None, role: str = "member"):
        self.name = name
        self.bus = bus or BusConfig()
        self.role = role                      # how to join: hub, member, auto, private (bus.rendezvous)
        self.joined_as = ""                   # what it became: "hub" or "member"
        self.stop_event = threading.Event()
        self.ready = threading.Event()        # set when started, or when starting failed (then `error` says why)
        self.error = ""
        self.session: zenoh.Session | None = None
        self._entities: list[Any] = []
        self._threads: list[threading.Thread] = []
        self._closed = False

    # ---- lifecycle ---------------------------------------------------------------------------------
    def open(self, joined: Joined | None = None) -> "Node":
        """Join the bus (or take over a session `joined` earlier, e.g. before slow device set-up, so a bus
        problem is reported first). A private or port-0 hub updates `bus.hub` to the endpoint actually bound,
        so other nodes of the run can be pointed at it. Raises BusStartError (one line, also in `error`)."""
        if self.session is None:
            try:
                joined = joined or join(self.bus, self.role)  # type: ignore[arg-type]
            except BusStartError as e:
                self.error = self.error or str(e)
                self.ready.set()
                raise
            if self.error.startswith("bus:"):       # an earlier failed join that this retry got past
                self.error = ""
                self.ready.clear()
            self.session, self.joined_as = joined.session, joined.role
            if joined.hub != self.bus.hub:
                self.bus = replace(self.bus, hub=joined.hub)
            # who is up, for others to ask (`blightscout/<robot>/<node>/alive/<zid>`, a Zenoh liveliness token)
            self._entities.append(self.session.liveliness().declare_token(
                alive_key(self.bus.robot, self.name, str(self.session.info.zid()))))
        return self

    def __enter__(self) -> "Node":
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    def setup(self) -> None:
        """Declare publishers, subscriptions and services (subclasses)."""

    def spin(self) -> None:
        """The node's main loop; the default waits for the stop event."""
        while not self.stop_event.wait(0.1):
            pass

    def teardown(self) -> None:
        """Release devices etc. (subclasses). Runs before the session closes."""

    def run(self) -> None:
        """open, setup, spin until stopped, teardown, close. Ctrl-C stops the node cleanly."""
        self.open()
        try:
            self.setup()
            self.spin()
        except KeyboardInterrupt:
            log.info("%s: interrupted", self.name)
        finally:
            self.stop_event.set()
            try:
                self.teardown()
            finally:
                self.close()

    def stop(self) -> None:
        self.stop_event.set()

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self.stop_event.set()
        for e in reversed(self._entities):
            try:
                e.undeclare()
            except Exception:  # noqa: BLE001 - already gone with the session
                pass
        if self.session is not None and not self.session.is_closed():
            self.session.close()  # wakes every reader thread blocked in recv()
        for t in self._threads:
            if t is not threading.current_thread():
                t.join(timeout=2.0)

    def run_in_thread(self) -> threading.Thread:
        """Start `run()` on a daemon thread (one-process mode). Stop with `stop()`; join the thread. A failure
        to start or run ends up in `error` (one line; the traceback only in the debug log) and sets `ready`."""
        def target() -> None:
            try:
                self.run()
            except Exception as e:  # noqa: BLE001 - reported through `error` to whoever waits on `ready`
                if not self.error:
                    self.error = f"{type(e).__name__}: {e}"
                log.debug("%s failed", self.name, exc_info=True)
            finally:
                self.ready.set()

        t = threading.Thread(target=target, name=f"node:{self.name}", daemon=True)
        t.start()
        return t

    # ---- keys ------------------------------------------------------------------------------------
    def key(self, topic: Topic, robot: str | None = None) -> str:
        return topic.key(robot or self.bus.robot)

    def _need_session(self) -> zenoh.Session:
        if self.session is None:
            self.open()
        assert self.session is not None
        return self.session

    def _thread(self, target: Callable[[], None], name: str) -> None:
        t = threading.Thread(target=target, name=f"{self.name}:{name}", daemon=True)
        self._threads.append(t)
        t.start()

    # ---- pub/sub ---------------------------------------------------------------------------------
    def publisher(self, topic: Topic, robot: str | None = None, reliable: bool = False) -> Publisher:
        """A publisher of `topic` (reliable: see Publisher)."""
        pub = Publisher(self._need_session(), self.key(topic, robot), topic, reliable=reliable,
                        shm_pool=self._shm_pool())
        self._entities.append(pub)
        return pub

    def _shm_pool(self) -> shm.Pool | None:
        """The shared-memory pool this node's publishers put large payloads from ([bus] shared_memory)."""
        return shm.pool(self.bus.shared_memory_pool_mb) if self.bus.shared_memory else None

    def raw_publisher(self, key: str, type_name: str) -> Publisher:
        pub = Publisher(self._need_session(), key, None, type_name, shm_pool=self._shm_pool())
        self._entities.append(pub)
        return pub

    def subscribe(self, topic: Topic, callback: Callable[[Message], None], robot: str | None = None,
                  newest_only: bool | None = None) -> None:
        """Call `callback(msg)` for each message of `topic`, on a thread of this node."""
        def on_raw(key: str, payload: bytes, type_name: str, stamp_ns: int) -> None:
            callback(codec.decode(type_name or codec.type_name(topic.message_type), payload))

        self.subscribe_raw(self.key(topic, robot), on_raw,
                           newest_only=topic.newest_only if newest_only is None else newest_only)

    def subscribe_raw(self, key_expr: str, callback: Callable[[str, bytes, str, int], None],
                      newest_only: bool = False, capacity: int = 4096, newest: int = 1,
                      skip: Callable[[str], bool] | None = None) -> None:
        """Call `callback(key, payload_bytes, type_name, receive_ns)` for every sample on `key_expr`: in order
        (a FIFO of `capacity` samples; a full one makes the publisher wait or drop), or with `newest_only` the
        newest `newest` samples (older ones are dropped while the callback is busy). `skip(key)` true: the
        sample is dropped unread (before its payload is copied out), e.g. one a tap already delivered."""
        handler = zenoh.handlers.RingChannel(newest) if newest_only else zenoh.handlers.FifoChannel(capacity)
        sub = self._need_session().declare_subscriber(key_expr, handler)
        self._entities.append(sub)

        def loop() -> None:
            while not self.stop_event.is_set():
                try:
                    s = sub.recv()
                except zenoh.ZError:
                    return  # session closed
                except Exception:  # noqa: BLE001
                    return
                try:
                    key = str(s.key_expr)
                    if skip is not None and skip(key):
                        del s
                        continue
                    att = s.attachment.to_bytes().decode() if s.attachment is not None else ""
                    payload, received = s.payload.to_bytes(), now_ns()
                    del s          # a shared-memory sample goes back to the sender's pool before the work
                    callback(key, payload, att, received)
                except Exception:  # noqa: BLE001 - a bad message must not kill the subscription
                    log.exception("%s: callback for %s failed", self.name, key_expr)

        self._thread(loop, f"sub:{key_expr}")

    # ---- queries ---------------------------------------------------------------------------------
    def serve(self, topic: Topic, handler: Callable[[Message], Message], robot: str | None = None) -> None:
        """Answer queries on `topic` with `handler(request) -> reply` (on a thread of this node; may block).
        An exception in the handler becomes an error reply the requester raises as RemoteError."""
        assert topic.reply_type is not None, f"{topic.relative()} is not a query topic"
        key = self.key(topic, robot)
        q = self._need_session().declare_queryable(key, zenoh.handlers.FifoChannel(256))
        self._entities.append(q)
        req_name = codec.type_name(topic.message_type)

        def loop() -> None:
            while not self.stop_event.is_set():
                try:
                    query = q.recv()
                except Exception:  # noqa: BLE001 - session closed
                    return
                try:
                    payload = query.payload.to_bytes() if query.payload is not None else b""
                    reply = handler(codec.decode(req_name, payload))
                    query.reply(key, reply.SerializeToString(), attachment=codec.attachment_for(reply))
                except Exception as e:  # noqa: BLE001
                    log.exception("%s: handler for %s failed", self.name, key)
                    try:
                        query.reply_err(f"{type(e).__name__}: {e}")
                    except Exception:  # noqa: BLE001
                        pass
                finally:
                    try:
                        query.drop()
                    except Exception:  # noqa: BLE001
                        pass

        self._thread(loop, f"serve:{key}")

    def request(self, topic: Topic, msg: Message, timeout_s: float = 5.0, robot: str | None = None,
                cancel: threading.Event | None = None) -> Message:
        """Send a query and wait for its reply (decoded as topic.reply_type).

        cancel: an event that ends the wait early (RequestCancelled, within about 50 ms of being set): a
        Ctrl-C must not sit out a capture's or a motion's whole timeout. The query itself is left to Zenoh,
        which drops its late reply."""
        assert topic.reply_type is not None, f"{topic.relative()} is not a query topic"
        key = self.key(topic, robot)
        payload, attachment = msg.SerializeToString(), codec.attachment_for(msg)
        if cancel is None:
            replies = self._need_session().get(key, payload=payload, attachment=attachment, timeout=timeout_s)
            for r in replies:
                return self._reply(topic, key, timeout_s, r.ok.payload.to_bytes() if r.ok is not None else None,
                                   None if r.ok is not None else r.err.payload.to_string())
            raise BusTimeout(f"no reply on {key} within {timeout_s:.1f} s (is the {topic.node} node running?)")
        if cancel.is_set():
            raise RequestCancelled(f"{key}: not sent, a stop was requested")
        first: list[tuple[bytes | None, str | None]] = []
        done = threading.Event()

        def on_reply(r: Any) -> None:      # Zenoh's callback thread; the payload is copied out here
            if not first:
                first.append((r.ok.payload.to_bytes(), None) if r.ok is not None else (None, r.err.payload.to_string()))
            done.set()

        self._need_session().get(key, payload=payload, attachment=attachment, timeout=timeout_s,
                                 handler=zenoh.handlers.Callback(on_reply, done.set))
        # Zenoh ends the query at timeout_s (the drop callback); the extra second only bounds a lost drop
        deadline = time.monotonic() + timeout_s + 1.0
        while not done.wait(0.05):
            if cancel.is_set():
                raise RequestCancelled(f"{key}: gave up waiting for the reply, a stop was requested")
            if time.monotonic() > deadline:
                break
        if first:
            return self._reply(topic, key, timeout_s, *first[0])
        raise BusTimeout(f"no reply on {key} within {timeout_s:.1f} s (is the {topic.node} node running?)")

    @staticmethod
    def _reply(topic: Topic, key: str, timeout_s: float, ok: bytes | None, err: str | None) -> Message:
        """The decoded reply, or the error it carries as BusTimeout (Zenoh's own timeout) / RemoteError."""
        if ok is not None:
            return codec.decode(codec.type_name(topic.reply_type), ok)
        if err == ZENOH_QUERY_TIMEOUT:  # Zenoh's own error reply: a server got the query, answered too late
            raise BusTimeout(f"no reply on {key} within {timeout_s:.1f} s (the {topic.node} node is running "
                             f"but did not answer in time)")
        raise RemoteError(f"{key}: {err}")


# ---- processes --------------------------------------------------------------------------------------

def _process_main(factory: str, args: tuple, kwargs: dict) -> None:
    module, _, attr = factory.partition(":")
    node: Node = getattr(importlib.import_module(module), attr)(*args, **kwargs)

    def on_signal(signum, frame) -> None:  # noqa: ARG001
        node.stop()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    try:
        node.run()
    except BusStartError as e:
        print(str(e), file=sys.stderr, flush=True)
        sys.exit(1)


def spawn_process(factory: str, *args: Any, **kwargs: Any) -> multiprocessing.Process:
    """Run `factory(*args, **kwargs)` (a "module:callable" returning a Node) in a new spawned process.

    Stop it with `proc.terminate()` (SIGTERM -> the node's stop event -> clean close) and `proc.join()`.
    """
    ctx = multiprocessing.get_context("spawn")
    p = ctx.Process(target=_process_main, args=(factory, args, kwargs), name=f"node:{factory}", daemon=False)
    p.start()
    return p
