"""InspectionLoop.capture against a camera service on the bus whose first acknowledged pair is lost on the way
(tests/bus/lossy_camera.py): the loop asks again after the short delivery wait, not after the whole capture
timeout."""
from __future__ import annotations

import time

from bus.node import Node
from pipeline.inspection import InspectionLoop, LoopOptions
from tests.bus.lossy_camera import DELIVERED_ID, full_capture, lossy_camera


def test_a_lost_pair_is_asked_for_again_after_the_delivery_wait(bus_config, tmp_path):
    with lossy_camera(bus_config) as camera:
        client = Node("inspection", bus_config)
        try:
            options = LoopOptions(capture_timeout_s=120.0, capture_retries=2)  # the default delivery wait (5 s)
            loop = InspectionLoop(client, parts=None, options=options, run_dir=tmp_path)
            camera.wait_until_received(loop._captures.wait)
            t0 = time.monotonic()
            msg = loop.capture()
            waited = time.monotonic() - t0
        finally:
            client.close()
    assert msg.capture_id == DELIVERED_ID and msg.left.data == full_capture("x", 2).left.data
    assert len(camera.requests) == 2, camera.requests
    # The old loop waited the whole capture timeout (120 s) for the lost pair; the bound is generous (busy cores).
    assert options.capture_delivery_timeout_s <= waited < 60.0, waited
