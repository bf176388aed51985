"""GenTL image component -> RGB conversion and the camera config's validation (no device needed)."""
from __future__ import annotations

import numpy as np
import pytest

from drivers.stereo_camera import HarvestersCameraConfig, StereoCameraConfig, StereoCameraError, frame_to_rgb
from drivers.stereo_pairing import PairingOptions


def test_pixel_formats():
    rgb = np.arange(2 * 3 * 3, dtype=np.uint8).reshape(2, 3, 3)
    np.testing.assert_array_equal(frame_to_rgb(rgb.reshape(-1), 3, 2, "RGB8"), rgb)
    np.testing.assert_array_equal(frame_to_rgb(rgb[..., ::-1].reshape(-1), 3, 2, "BGR8"), rgb)
    rgba = np.dstack([rgb, np.full((2, 3), 255, np.uint8)])
    np.testing.assert_array_equal(frame_to_rgb(rgba.reshape(-1), 3, 2, "RGBa8"), rgb)
    bgra = np.dstack([rgb[..., ::-1], np.full((2, 3), 255, np.uint8)])
    np.testing.assert_array_equal(frame_to_rgb(bgra.reshape(-1), 3, 2, "BGRa8"), rgb)
    mono = np.arange(6, dtype=np.uint8)
    out = frame_to_rgb(mono, 3, 2, "Mono8")
    assert out.shape == (2, 3, 3) and np.all(out[..., 0] == out[..., 2])
    bayer = np.zeros((4, 4), np.uint8)
    bayer[0::2, 0::2] = 200  # RG pattern: red sites
    out = frame_to_rgb(bayer.reshape(-1), 4, 4, "BayerRG8")
    assert out.shape == (4, 4, 3) and out[1, 1, 0] > out[1, 1, 2]
    with pytest.raises(StereoCameraError, match="unsupported pixel format 'YUV422'"):
        frame_to_rgb(mono, 3, 2, "YUV422")


def test_output_does_not_alias_the_gentl_buffer():
    buf = np.zeros(2 * 3 * 3, np.uint8)
    out = frame_to_rgb(buf, 3, 2, "RGB8")
    buf[:] = 9  # the producer reuses its buffer after queue()
    assert out.max() == 0


def test_config_validation(monkeypatch, tmp_path):
    assert StereoCameraConfig is HarvestersCameraConfig
    with pytest.raises(ValueError, match="clock_sync: must be 'latch' or 'host'"):
        HarvestersCameraConfig(clock_sync="ptp")
    cfg = HarvestersCameraConfig(pairing={"max_skew_ns": 5})
    assert isinstance(cfg.pairing, PairingOptions) and cfg.pairing.max_skew_ns == 5
    monkeypatch.setenv("GENICAM_GENTL64_PATH", str(tmp_path))
    with pytest.raises(StereoCameraError, match="no GenTL producer"):
        HarvestersCameraConfig().resolve_cti()
    (tmp_path / "Spinnaker_GenTL.cti").write_bytes(b"")
    assert HarvestersCameraConfig().resolve_cti().name == "Spinnaker_GenTL.cti"


class _Node:
    def __init__(self, value=None, on_execute=None):
        self.value = value
        self._on_execute = on_execute

    def execute(self):
        self._on_execute()


def test_clock_latch_maps_camera_time_to_host_time():
    """TimestampLatch + TimestampLatchValue give offset = host time at the latch - camera time."""
    from types import SimpleNamespace

    from drivers.stereo_camera import HarvestersStereoCamera, _Device

    host = [1_000_000_000_000]

    def clock():
        host[0] += 1000  # 1 us per read
        return host[0]

    value = _Node(0)
    latch = _Node(on_execute=lambda: setattr(value, "value", host[0] - 7_000_000_000 + 500))  # camera 7 s behind
    nm = SimpleNamespace(TimestampLatch=latch, TimestampLatchValue=value)
    cam = HarvestersStereoCamera(HarvestersCameraConfig(), clock_ns=clock)
    dev = _Device("left", cam.settings["left"], SimpleNamespace(remote_device=SimpleNamespace(node_map=nm)))
    offset = cam._latch_offset(dev)
    assert abs(offset - 7_000_000_000) <= 1000
    no_latch = _Device("left", cam.settings["left"],
                       SimpleNamespace(remote_device=SimpleNamespace(node_map=SimpleNamespace())))
    assert cam._latch_offset(no_latch) is None


def test_usbfs_memory_warning(tmp_path):
    from drivers.stereo_camera import usbfs_memory_warning

    p = tmp_path / "usbfs_memory_mb"
    p.write_text("16\n")
    assert "16 MB" in usbfs_memory_warning(p)
    p.write_text("1000\n")
    assert usbfs_memory_warning(p) is None
    p.write_text("0\n")
    assert usbfs_memory_warning(p) is None
    assert usbfs_memory_warning(tmp_path / "absent") is None
