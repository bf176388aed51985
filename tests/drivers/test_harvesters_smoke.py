"""Smoke test of the real harvesters code path with the genicam wheel's software producer ``viky.cti``.

viky offers free-running virtual cameras (serials "0", "1", "2"; RGBa8/Mono8, no trigger or exposure
features, no timestamps), so this checks open-by-serial, configuration (lenient), start, fetch -> numpy, stop
and destroy. It cannot test triggering: that is what the fake board + fake cameras tests do.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from drivers.stereo_camera import HarvestersCameraConfig, HarvestersStereoCamera, StereoCamera, StereoCameraError


def _viky() -> Path:
    try:
        import genicam
    except ImportError as e:
        pytest.skip(f"genicam not importable: {e}")
    p = Path(genicam.__file__).parent / "viky.cti"
    if not p.is_file():
        pytest.skip(f"viky.cti not shipped at {p}")
    try:
        from harvesters.core import Harvester
        h = Harvester()
        h.add_file(str(p))
        h.update()
        n = len(h.device_info_list)
        h.reset()
    except Exception as e:  # noqa: BLE001
        pytest.skip(f"viky.cti cannot be loaded here: {e}")
    if n < 2:
        pytest.skip(f"viky.cti offers {n} devices, need 2")
    return p


def _cfg(cti: Path, **kw) -> HarvestersCameraConfig:
    base = dict(cti_path=str(cti), left_serial="0", right_serial="1", strict=False, clock_sync="host",
                fetch_timeout_s=0.05)
    return HarvestersCameraConfig(**{**base, **kw})


def test_viky_open_configure_fetch_stop():
    cti = _viky()
    cam = HarvestersStereoCamera(_cfg(cti))
    assert isinstance(cam, StereoCamera)
    with cam:
        skipped = cam.skipped_settings
        # viky has no trigger/exposure features: lenient mode skips and lists them.
        assert any(s.startswith("TriggerMode=") for s in skipped["left"])
        assert any(s.startswith("ExposureTime=") for s in skipped["right"])
        # what doctor prints, read back from the devices: serial and pixel format (viky lacks the rest: "?")
        described = cam.describe()
        assert described["left"].startswith("serial 0,") and described["right"].startswith("serial 1,")
        assert "RGBa8" in described["left"] and "trigger ?" in described["left"]
        cam.start(triggered=False)
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and not (cam.latest_frame("left") and cam.latest_frame("right")):
            time.sleep(0.05)
        cam.stop()
        for side in ("left", "right"):
            f = cam.latest_frame(side)
            assert f is not None, f"no frame from the {side} viky camera"
            assert f.image.ndim == 3 and f.image.shape[2] == 3 and f.image.dtype == np.uint8
            assert f.image.shape[0] > 0 and f.image.shape[1] > 0
            assert f.exposure_us == 100.0  # no chunk data: the configured value
        st = cam.stats()
        assert st.left.frames > 0 and st.right.frames > 0
        assert st.left.stamp_source == "host-receive"


def test_viky_strict_mode_names_the_missing_feature():
    cti = _viky()
    cam = HarvestersStereoCamera(_cfg(cti, strict=True))
    with pytest.raises(StereoCameraError, match=r"left camera firefly_left \(serial 0\): cannot set TriggerMode"):
        cam.connect()


def test_unknown_serial_lists_what_was_found():
    cti = _viky()
    cam = HarvestersStereoCamera(_cfg(cti, left_serial="21039765"))
    with pytest.raises(StereoCameraError, match=r"serial 21039765 not found .*found serials: \['0', '1', '2'\]"):
        cam.connect()


def test_missing_producer():
    cam = HarvestersStereoCamera(HarvestersCameraConfig(cti_path="/nonexistent/Spinnaker_GenTL.cti"))
    with pytest.raises(StereoCameraError, match="Spinnaker_GenTL.cti does not exist"):
        cam.connect()
