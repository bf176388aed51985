"""The rig's Spinnaker camera settings and their GenICam write sequence."""
from __future__ import annotations

import pytest

from drivers.camera_settings import (RIG_CAMERA_SETTINGS, CameraSettingsError, genicam_sequence,
                                     load_camera_settings)


def test_rig_settings():
    left = load_camera_settings(RIG_CAMERA_SETTINGS, "firefly_left")
    right = load_camera_settings(RIG_CAMERA_SETTINGS, "firefly_right")
    assert (left.serial_number, right.serial_number) == ("21039765", "21081518")
    assert (left.trigger_source, left.trigger_activation, left.trigger_selector) == ("Line3", "FallingEdge", "FrameStart")
    assert left.exposure_us == 100.0 and left.gain_db == 0.0 and left.exposure_auto == "Off"
    assert (left.width, left.height, left.pixel_format) == (1440, 1080, "RGB8")
    assert left.balance_ratio_red == pytest.approx(1.43355) and left.balance_ratio_blue == pytest.approx(3.06255)
    assert set(left.chunks) == {"FrameID", "ExposureTime", "Gain", "Timestamp"}


def test_sequence_order():
    seq = genicam_sequence(load_camera_settings(RIG_CAMERA_SETTINGS, "firefly_left"))
    names = [w.node for w in seq]
    assert seq[0].node == "TriggerMode" and seq[0].value == "Off"
    assert seq[-1].node == "TriggerMode" and seq[-1].value == "On"
    assert names.index("TriggerSource") < names.index("TriggerActivation") < names.index("ExposureTime")
    assert ("ExposureTime", 100.0) in [(w.node, w.value) for w in seq]
    # White balance: selector before each ratio.
    i = [k for k, w in enumerate(seq) if w.node == "BalanceRatioSelector"]
    assert [seq[k].value for k in i] == ["Red", "Blue"] and seq[i[0] + 1].value == pytest.approx(1.43355)
    chunk_sel = [w.value for w in seq if w.node == "ChunkSelector"]
    assert "Timestamp" in chunk_sel and "FrameID" in chunk_sel


def test_bad_settings(tmp_path):
    with pytest.raises(CameraSettingsError, match="firefly_middle: missing camera section"):
        load_camera_settings(RIG_CAMERA_SETTINGS, "firefly_middle")
    p = tmp_path / "c.yaml"
    p.write_text("cam:\n  serial_number: '1'\n  exposure_time: fast\n")
    with pytest.raises(CameraSettingsError, match=r"c.yaml: cam.exposure_time: expected float"):
        load_camera_settings(p, "cam")
    p.write_text("cam:\n  exposure_time: 10\n")
    with pytest.raises(CameraSettingsError, match=r"cam.serial_number: missing"):
        load_camera_settings(p, "cam")
