"""InspectionLoop.capture against a camera service on the bus whose first acknowledged pair is lost on the way
(camera images are dropped under congestion by design): the loop asks again after the short delivery wait,
not after the whole capture timeout."""
from __future__ import annotations

import threading
import time

import numpy as np

from bus import messages as m
from bus import topics
from bus.convert import image_to_msg
from bus.node import Node
from bus.stereo import split_capture
from pipeline.inspection import InspectionLoop, LoopOptions


def _full(capture_id: str, seq: int) -> m.StereoCapture:
    cap = m.StereoCapture(capture_id=capture_id, trigger_seq=seq, trigger_stamp_ns=1000 + seq)
    for side in ("left", "right"):
        image_to_msg(np.full((2, 4, 3), seq, np.uint8), cap.trigger_stamp_ns, f"camera_{side}_optical_frame",
                     out=getattr(cap, side))
    return cap


def test_a_lost_pair_is_asked_for_again_after_the_delivery_wait(bus_config, tmp_path):
    camera = Node("drivers", bus_config, role="hub").open()   # the hub first: members fail fast without it
    client = Node("inspection", bus_config)
    requests: list[str] = []
    lock = threading.Lock()
    try:
        pubs = [camera.publisher(t) for t in (topics.CAMERA_STEREO, topics.CAMERA_LEFT_IMAGE,
                                              topics.CAMERA_RIGHT_IMAGE)]

        def on_capture(req: m.CaptureRequest) -> m.CaptureReply:
            with lock:
                requests.append(req.request_id)
                n = len(requests)
            if n == 1:  # acknowledged, but its pair never reaches the subscriber
                return m.CaptureReply(request_id=req.request_id, ok=True, capture_id="run-000001", trigger_seq=1)
            publish(_full("run-000002", 2))  # published before the reply, as drivers/camera_service.py does
            return m.CaptureReply(request_id=req.request_id, ok=True, capture_id="run-000002", trigger_seq=2)

        def publish(capture: m.StereoCapture) -> None:
            pairing, left, right = split_capture(capture)
            pubs[1].put(left)
            pubs[2].put(right)
            pubs[0].put(pairing)

        camera.serve(topics.CAMERA_CAPTURE, on_capture)
        options = LoopOptions(capture_timeout_s=120.0, capture_retries=2)  # the default delivery wait (5 s)
        loop = InspectionLoop(client, parts=None, options=options, run_dir=tmp_path)
        deadline = time.monotonic() + 30.0
        while loop._captures.wait("warm-up", 0.2) is None:  # the loop's subscriptions are live (busy cores)
            assert time.monotonic() < deadline, "the loop never received a published capture"
            publish(_full("warm-up", 0))
        t0 = time.monotonic()
        msg = loop.capture()
        waited = time.monotonic() - t0
    finally:
        client.close()
        camera.close()
    assert msg.capture_id == "run-000002" and msg.left.data == _full("x", 2).left.data
    assert len(requests) == 2, requests
    # The old loop waited the whole capture timeout (120 s) for the lost pair; the bound is generous (busy cores).
    assert options.capture_delivery_timeout_s <= waited < 60.0, waited
