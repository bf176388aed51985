"""`PerceptionConfig`: the [perception] section: processing resolution, matcher and detector choice, and the
options of each algorithm as sub-tables ([perception.sgbm], [perception.yolo], ...)."""
from __future__ import annotations

from dataclasses import dataclass, field

from pipeline.perception.detection import BACKGROUND
from pipeline.perception.observation import ObservationOptions
from pipeline.perception.onnx_stereo import OnnxStereoOptions
from pipeline.perception.oracle import OracleOptions
from pipeline.perception.oracle_profiles import DEFAULT_PROFILE, apply_oracle_profile
from pipeline.perception.rectify import RECTIFY_METHODS
from pipeline.perception.sgbm import SgbmOptions
from pipeline.perception.yolo_seg import YoloSegOptions

MATCHERS = ("sgbm", "onnx")
DETECTORS = ("oracle", "model", "yolo", "none")  # "yolo": the older name of "model"


@dataclass
class CloudOptions:
    """Options of the lifting step (TOML section [perception.cloud]).

    max_range_m: Euclidean range from the left camera beyond which a measured pixel is not an occupied
        endpoint: it becomes a free-only ray of length max_range_m (the surface is farther).
    background_class, background_confidence: label of pixels outside every instance mask (the paper: -1, 0.3;
        keep the confidence <= the detection threshold so background never out-votes a detection, §7.5).
    stride_px: lift every stride-th pixel in u and v (1 = all).
    free_rays_for_unmeasured: pixels without disparity (no match, occluded, textureless) become free-only rays
        of length max_range_m, as the paper's code does; False drops them.
    drop_unmeasured_detections: an unmeasured pixel inside an instance mask produces nothing (a symptom is
        seen there, so no free ray may be carved through it).
    """

    max_range_m: float = 1.2
    background_class: int = BACKGROUND
    background_confidence: float = 0.3
    stride_px: int = 1
    free_rays_for_unmeasured: bool = True
    drop_unmeasured_detections: bool = True

    def __post_init__(self) -> None:
        if not self.max_range_m > 0:
            raise ValueError(f"max_range_m: must be > 0, got {self.max_range_m}")
        if not 0.0 <= self.background_confidence <= 1.0:
            raise ValueError(f"background_confidence: must be in [0, 1], got {self.background_confidence}")
        if self.stride_px < 1:
            raise ValueError(f"stride_px: must be >= 1, got {self.stride_px}")


@dataclass
class PerceptionConfig:
    """Perception options (TOML section [perception], sub-tables per algorithm).

    width, height: processing resolution (px) of the rectified pair, depth and cloud. The default 448 x 336
        (isotropic 0.311 of 1440 x 1080) is what benchmarks/perception.py showed fits the 250 ms budget on
        2 cores with SGBM + the oracle; the paper used 448 x 224 (anisotropic).
    rectify_method: "pyramid" (pyrDown the raw pair, then one remap straight to the processing size: ~7 ms for
        both images) or "full" (calib's full-resolution remap then area resize: ~50-130 ms); see rectify.py.
    matcher: "sgbm" (OpenCV, default) or "onnx" (FoundationStereo-class model, `onnx_stereo.model_path`).
    detector: "oracle" (SIMULATED captures only), "model" (a trained ONNX YOLO-seg network at
        `yolo.model_path`; "yolo" is the same) or "none".
    oracle_profile: named parameter set of the SIMULATED oracle's noise model (oracle_profiles.py):
        "default" (the hand-set `OracleOptions`, used by every experiment table so far) or
        "network-calibrated" (refitted to the shipped network's P(detect) per distance band and FP rate,
        docs/results/oracle_calibration_2026-12-16.md). Its values replace the [perception.oracle] fields it
        lists unless a field was set there to a non-default value.
    observation: how each detection is placed in 3D for the map's instance layer (observation.py).
    """

    width: int = 448
    height: int = 336
    rectify_method: str = "pyramid"
    matcher: str = "sgbm"
    detector: str = "oracle"
    oracle_profile: str = DEFAULT_PROFILE
    sgbm: SgbmOptions = field(default_factory=SgbmOptions)
    onnx_stereo: OnnxStereoOptions = field(default_factory=OnnxStereoOptions)
    yolo: YoloSegOptions = field(default_factory=YoloSegOptions)
    oracle: OracleOptions = field(default_factory=OracleOptions)
    cloud: CloudOptions = field(default_factory=CloudOptions)
    observation: ObservationOptions = field(default_factory=ObservationOptions)

    def __post_init__(self) -> None:
        if not (16 <= self.width <= 8192 and 16 <= self.height <= 8192):
            raise ValueError(f"width, height: must be in [16, 8192], got {self.width} x {self.height}")
        if self.rectify_method not in RECTIFY_METHODS:
            raise ValueError(f"rectify_method: must be one of {RECTIFY_METHODS}, got {self.rectify_method!r}")
        if self.matcher not in MATCHERS:
            raise ValueError(f"matcher: must be one of {MATCHERS}, got {self.matcher!r}")
        if self.detector not in DETECTORS:
            raise ValueError(f"detector: must be one of {DETECTORS}, got {self.detector!r}")
        self.oracle = apply_oracle_profile(self.oracle, self.oracle_profile)

    @property
    def size(self) -> tuple[int, int]:
        return (self.width, self.height)
