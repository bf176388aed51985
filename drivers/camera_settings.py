"""Camera settings of the rig (Spinnaker ROS wrapper YAML) and their GenICam SFNC node sequence.

``load_camera_settings(path, section)`` reads one camera's section of ``firefly_config_spinnaker.yaml``
(bundled as ``drivers/data/firefly_config_spinnaker.yaml``: serial numbers, hardware trigger on Line3
falling edge, 100 us timed exposure, gain 0, black level, gamma, white balance, chunk data);
``genicam_sequence(settings)`` turns it into the ordered node writes that any SFNC camera accepts (trigger
off while configuring, trigger on last).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import yaml

RIG_CAMERA_SETTINGS: Path = Path(__file__).resolve().parent / "data" / "firefly_config_spinnaker.yaml"


class CameraSettingsError(ValueError):
    """A camera settings file is malformed: names the file, section and key."""


@dataclass(frozen=True)
class CameraSettings:
    """One camera's acquisition settings (units in the names; strings are SFNC enumeration entries)."""

    name: str
    serial_number: str
    width: int = 1440
    height: int = 1080
    pixel_format: str = "RGB8"
    trigger_mode: str = "On"
    trigger_selector: str = "FrameStart"
    trigger_source: str = "Line3"
    trigger_activation: str = "FallingEdge"
    line_selector: str = "Line3"
    line_mode: str = "Input"
    exposure_mode: str = "Timed"
    exposure_auto: str = "Off"
    exposure_us: float = 100.0
    gain_auto: str = "Off"
    gain_db: float = 0.0
    black_level_selector: str = "All"
    black_level: float = 1.7
    gamma_enable: bool = True
    gamma: float = 1.0
    balance_ratio_red: float = 1.43355
    balance_ratio_blue: float = 3.06255
    acquisition_mode: str = "Continuous"
    chunk_mode_active: bool = True
    chunks: tuple[str, ...] = ("FrameID", "ExposureTime", "Gain", "Timestamp")
    buffer_queue_size: int = 4


# Spinnaker's legacy pixel format names -> SFNC names.
_PIXEL_FORMATS = {"RGB8Packed": "RGB8", "BGR8Packed": "BGR8", "BayerRG8": "BayerRG8", "Mono8": "Mono8"}


def load_camera_settings(path: str | Path = RIG_CAMERA_SETTINGS, section: str = "firefly_left") -> CameraSettings:
    """Read one camera's section of a Spinnaker ROS wrapper YAML (``firefly_config_spinnaker.yaml``)."""
    path = Path(path)
    try:
        doc = yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        raise CameraSettingsError(f"{path}: <yaml>: not valid YAML: {e}") from None
    if not isinstance(doc, dict) or section not in doc or not isinstance(doc[section], dict):
        raise CameraSettingsError(f"{path}: {section}: missing camera section "
                                  f"(sections: {sorted(k for k, v in (doc or {}).items() if isinstance(v, dict))})")
    s = doc[section]

    def get(key, typ, default=None):
        if key not in s:
            if default is None:
                raise CameraSettingsError(f"{path}: {section}.{key}: missing")
            return default
        v = s[key]
        try:
            if typ is bool:
                if not isinstance(v, bool):
                    raise TypeError
                return v
            return typ(v)
        except (TypeError, ValueError):
            raise CameraSettingsError(f"{path}: {section}.{key}: expected {typ.__name__}, got {v!r}") from None

    chunks = tuple(s[k] for k in ("chunk_selector_frame_id", "chunk_selector_exposure_time",
                                  "chunk_selector_gain", "chunk_selector_timestamp")
                   if k in s and s.get(k.replace("selector", "enable"), False))
    pixel = get("pixel_format", str, "RGB8")
    out = CameraSettings(
        name=section,
        serial_number=get("serial_number", str),
        width=get("width", int, 1440),
        height=get("height", int, 1080),
        pixel_format=_PIXEL_FORMATS.get(pixel, pixel),
        trigger_mode=get("trigger_mode", str, "On"),
        trigger_selector=get("trigger_selector", str, "FrameStart"),
        trigger_source=get("trigger_source", str, "Line3"),
        trigger_activation=get("trigger_activation", str, "FallingEdge"),
        line_selector=get("line_selector", str, "Line3"),
        line_mode=get("line_mode", str, "Input"),
        exposure_mode=get("exposure_mode", str, "Timed"),
        exposure_auto=get("exposure_auto", str, "Off"),
        exposure_us=get("exposure_time", float, 100.0),
        gain_auto=get("gain_auto", str, "Off"),
        gain_db=get("gain", float, 0.0),
        black_level_selector=get("black_level_selector", str, "All"),
        black_level=get("black_level", float, 0.0),
        gamma_enable=get("gamma_enable", bool, False) if "gamma_enable" in s else False,
        gamma=get("gamma", float, 1.0),
        balance_ratio_red=get("balance_ratio_red", float, 1.0),
        balance_ratio_blue=get("balance_ratio_blue", float, 1.0),
        acquisition_mode=get("acquisition_mode", str, "Continuous"),
        chunk_mode_active=get("chunk_mode_active", bool, False) if "chunk_mode_active" in s else False,
        chunks=chunks,
        buffer_queue_size=get("buffer_queue_size", int, 4),
    )
    if out.width <= 0 or out.height <= 0:
        raise CameraSettingsError(f"{path}: {section}.width/height: must be positive, got {out.width}x{out.height}")
    if not out.exposure_us > 0:
        raise CameraSettingsError(f"{path}: {section}.exposure_time: must be > 0 us, got {out.exposure_us}")
    return out


@dataclass(frozen=True)
class NodeWrite:
    """Set GenICam node ``node`` to ``value`` (or execute it when value is None). ``essential`` writes must
    succeed on a real camera (triggering, exposure, format); the others are applied when the node exists."""

    node: str
    value: object
    essential: bool = True


def genicam_sequence(s: CameraSettings) -> list[NodeWrite]:
    """The ordered SFNC writes for ``s``: trigger off, trigger routing, exposure, gain, image format,
    colour, chunks, acquisition mode, and trigger mode last (DRIVERS.md §5)."""
    w = NodeWrite
    seq = [
        w("TriggerMode", "Off"),
        w("TriggerSelector", s.trigger_selector),
        w("TriggerSource", s.trigger_source),
        w("TriggerActivation", s.trigger_activation),
        w("LineSelector", s.line_selector, False),
        w("LineMode", s.line_mode, False),
        w("ExposureAuto", s.exposure_auto),
        w("ExposureMode", s.exposure_mode),
        w("ExposureTime", float(s.exposure_us)),
        w("GainAuto", s.gain_auto),
        w("Gain", float(s.gain_db)),
        w("Width", int(s.width)),
        w("Height", int(s.height)),
        w("PixelFormat", s.pixel_format),
        w("BlackLevelSelector", s.black_level_selector, False),
        w("BlackLevel", float(s.black_level), False),
        w("GammaEnable", bool(s.gamma_enable), False),
        w("Gamma", float(s.gamma), False),
        w("BalanceWhiteAuto", "Off", False),
        w("BalanceRatioSelector", "Red", False),
        w("BalanceRatio", float(s.balance_ratio_red), False),
        w("BalanceRatioSelector", "Blue", False),
        w("BalanceRatio", float(s.balance_ratio_blue), False),
        w("ChunkModeActive", bool(s.chunk_mode_active), False),
    ]
    if s.chunk_mode_active:
        for c in s.chunks:
            seq += [w("ChunkSelector", c, False), w("ChunkEnable", True, False)]
    seq += [
        w("AcquisitionMode", s.acquisition_mode),
        w("TriggerMode", s.trigger_mode),
    ]
    return seq
