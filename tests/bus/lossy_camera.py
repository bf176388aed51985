"""A camera/capture service on the bus whose first acknowledged pair is lost on the way (camera images are
dropped under congestion by design): it acknowledges capture "run-000001" and never publishes it, then answers
every later request by publishing "run-000002" (images first, the pairing last) before replying, as
drivers/camera_service.py does. Helpers for the capture clients' tests."""
from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import numpy as np

from bus import messages as m
from bus import topics
from bus.convert import image_to_msg
from bus.node import Node
from bus.stereo import split_capture

LOST_ID, DELIVERED_ID = "run-000001", "run-000002"


def full_capture(capture_id: str, seq: int) -> m.StereoCapture:
    """A capture with 2x4 rgb8 images filled with `seq`, stamped at trigger time 1000 + seq ns."""
    cap = m.StereoCapture(capture_id=capture_id, trigger_seq=seq, trigger_stamp_ns=1000 + seq)
    for side in ("left", "right"):
        image_to_msg(np.full((2, 4, 3), seq, np.uint8), cap.trigger_stamp_ns, f"camera_{side}_optical_frame",
                     out=getattr(cap, side))
    return cap


class LossyCamera:
    """The service's side: `requests` holds the request ids it answered, in order."""

    def __init__(self, node: Node):
        self.requests: list[str] = []
        self._lock = threading.Lock()
        self._pubs = [node.publisher(t) for t in (topics.CAMERA_LEFT_IMAGE, topics.CAMERA_RIGHT_IMAGE,
                                                  topics.CAMERA_STEREO)]
        node.serve(topics.CAMERA_CAPTURE, self._on_capture)

    def publish(self, capture: m.StereoCapture) -> None:
        pairing, left, right = split_capture(capture)
        for pub, msg in zip(self._pubs, (left, right, pairing)):
            pub.put(msg)

    def wait_until_received(self, received: Callable[[str, float], object], timeout_s: float = 30.0) -> None:
        """Publish a "warm-up" capture until `received(capture_id, timeout_s)` (a CaptureWaiter.wait) has it:
        the client's subscriptions are live (on busy cores that takes a while)."""
        deadline = time.monotonic() + timeout_s
        while received("warm-up", 0.2) is None:
            assert time.monotonic() < deadline, "the client never received a published capture"
            self.publish(full_capture("warm-up", 0))

    def _on_capture(self, req: m.CaptureRequest) -> m.CaptureReply:
        with self._lock:
            self.requests.append(req.request_id)
            first = len(self.requests) == 1
        if first:  # acknowledged, but its pair never reaches the subscriber
            return m.CaptureReply(request_id=req.request_id, ok=True, capture_id=LOST_ID, trigger_seq=1)
        self.publish(full_capture(DELIVERED_ID, 2))  # published before the reply
        return m.CaptureReply(request_id=req.request_id, ok=True, capture_id=DELIVERED_ID, trigger_seq=2)


@contextmanager
def lossy_camera(bus_config) -> Iterator[LossyCamera]:
    """A LossyCamera on a hub node of its own (open first: members fail fast without a hub), closed after."""
    node = Node("drivers", bus_config, role="hub").open()
    try:
        yield LossyCamera(node)
    finally:
        node.close()
