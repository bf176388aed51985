"""Latched topics: state a late joiner still gets (camera calibration, static transforms).

Zenoh has no latching of its own. A latched publisher (`latched_publisher(node, topic)`) keeps the last
message it put and answers queries on the topic's own key with it; `fetch_latched(session, robot)` asks every
latched topic of the table (one `get` per key, never a wildcard: a wildcard would also hit command queryables
such as `camera/capture`) and returns what their publishers hold. The recorder does this when it starts, so a
recording begun after the drivers still holds the calibration and static transforms, and it repeats the latest
latched messages at the start of every split file.
"""
from __future__ import annotations

import logging
import threading

import zenoh
from google.protobuf.message import Message

from bus import codec, topics
from bus.node import Node, Publisher
from bus.topics import Topic

log = logging.getLogger(__name__)


class LatchedPublisher:
    """A `Publisher` that also serves its last message to queries on its key (see the module docstring)."""

    def __init__(self, node: Node, topic: Topic, robot: str | None = None):
        self._pub: Publisher = node.publisher(topic, robot)
        self.key = self._pub.key
        self.topic = topic
        self._lock = threading.Lock()
        self._last: tuple[bytes, bytes] | None = None      # (payload, attachment)
        queryable = node._need_session().declare_queryable(self.key, zenoh.handlers.FifoChannel(64))
        node._entities.append(queryable)

        def loop() -> None:
            while not node.stop_event.is_set():
                try:
                    query = queryable.recv()
                except Exception:  # noqa: BLE001 - session closed
                    return
                try:
                    with self._lock:
                        last = self._last
                    if last is not None:
                        query.reply(self.key, last[0], attachment=last[1])
                except Exception:  # noqa: BLE001 - the asker went away
                    log.debug("latched %s: reply failed", self.key, exc_info=True)
                finally:
                    try:
                        query.drop()
                    except Exception:  # noqa: BLE001
                        pass

        node._thread(loop, f"latched:{self.key}")

    @property
    def count(self) -> int:
        return self._pub.count

    def put(self, msg: Message) -> None:
        self._pub.put(msg)
        with self._lock:
            self._last = (msg.SerializeToString(), codec.attachment_for(msg))

    def put_bytes(self, payload: bytes, type_name: str) -> None:
        self._pub.put_bytes(payload, type_name)
        with self._lock:
            self._last = (bytes(payload), type_name.encode())

    def undeclare(self) -> None:
        self._pub.undeclare()


def latched_publisher(node: Node, topic: Topic, robot: str | None = None) -> LatchedPublisher:
    """A publisher of `topic` (a latched one, `topic.latched`) that late joiners can query."""
    if not topic.latched:
        raise ValueError(f"{topic.relative()} is not a latched topic (bus/topics.py)")
    return LatchedPublisher(node, topic, robot)


def latched_topics() -> tuple[Topic, ...]:
    return tuple(t for t in topics.ALL if t.latched)


def fetch_latched(session: zenoh.Session, robot: str, timeout_s: float = 1.0) -> list[tuple[str, bytes, str]]:
    """(key, payload, type name) of the latest message of every latched topic of `robot` whose publisher
    answers within `timeout_s` (all keys asked at once)."""
    pending = [(t, session.get(t.key(robot), timeout=timeout_s)) for t in latched_topics()]
    out: list[tuple[str, bytes, str]] = []
    for t, replies in pending:
        for r in replies:
            if r.ok is None:
                continue
            att = r.ok.attachment.to_bytes().decode() if r.ok.attachment is not None else ""
            out.append((str(r.ok.key_expr), r.ok.payload.to_bytes(), att or codec.type_name(t.message_type)))
            break
    return out
