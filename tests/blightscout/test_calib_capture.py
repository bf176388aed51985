"""The calibration tool's LiveRig.capture (blightscout/commands/calib.py) against a camera service on the bus
whose first acknowledged pair is lost on the way (tests/bus/lossy_camera.py): it asks again after the short
delivery wait (bus.stereo.CAPTURE_DELIVERY_TIMEOUT_S), not after the rig's whole timeout."""
from __future__ import annotations

import time

import numpy as np

from blightscout.commands.calib import LiveRig
from bus.stereo import CAPTURE_DELIVERY_TIMEOUT_S
from tests.bus.lossy_camera import lossy_camera


def test_a_lost_pair_is_asked_for_again_after_the_delivery_wait(bus_config):
    with lossy_camera(bus_config) as camera:
        rig = LiveRig(bus_config, timeout_s=120.0)
        try:
            camera.wait_until_received(rig._captures.wait)
            t0 = time.monotonic()
            data = rig.capture("pose0")
            waited = time.monotonic() - t0
        finally:
            rig.close()
    np.testing.assert_array_equal(data.left, np.full((2, 4, 3), 2, np.uint8))
    assert len(camera.requests) == 2, camera.requests
    # The old rig waited its whole timeout (120 s) for the lost pair; the bound is generous (busy cores).
    assert CAPTURE_DELIVERY_TIMEOUT_S <= waited < 60.0, waited
