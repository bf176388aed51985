"""`Perception`: one stereo capture -> rectified pair -> disparity/depth -> instance masks -> semantic cloud."""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from pipeline.perception.cloud import SemanticCloud, lift_semantic_cloud
from pipeline.perception.config import PerceptionConfig
from pipeline.perception.detection import Detection, DetectionContext, Detector
from pipeline.perception.errors import FrameError
from pipeline.perception.frame import StereoFrame
from pipeline.perception.observation import place_detections
from pipeline.perception.onnx_stereo import OnnxStereoMatcher
from pipeline.perception.oracle import OracleDetector
from pipeline.perception.oracle_profiles import DEFAULT_PROFILE
from pipeline.perception.rasterize import rasterize_detections
from pipeline.perception.rectify import Rectifier
from pipeline.perception.score_calibration import calibration_key, load_calibration
from pipeline.perception.sgbm import SgbmMatcher
from pipeline.perception.stereo import StereoMatcher, disparity_to_depth
from pipeline.perception.yolo_seg import YoloSegDetector


@dataclass
class PerceptionResult:
    """Everything one capture produced.

    detections: instances in processing-resolution rectified-left pixels, by descending score.
    cloud: the semantic cloud in the map frame.
    timings_s: seconds per stage: rectify, stereo, detection, lifting, total.
    left_rect: rectified left RGB at the processing resolution; disparity_px, depth_m (NaN = none),
    class_map, conf_map: per-pixel maps at the same resolution; instance_map: index into `detections` of the
    instance that won each pixel (-1 none); intrinsics: their rectified intrinsics.
    simulated: the capture (and, with the oracle, every detection) is simulated.
    observations: each detection placed in 3D for the map's instance layer (map frame; observation.py), in
    the order of `detections` (those without depth left out); T_map_rect: the rectified left camera's pose.
    """

    capture_id: int
    stamp_ns: int
    detections: list[Detection]
    cloud: SemanticCloud
    timings_s: dict[str, float]
    left_rect: np.ndarray
    disparity_px: np.ndarray
    depth_m: np.ndarray
    class_map: np.ndarray
    conf_map: np.ndarray
    intrinsics: object
    simulated: bool = False
    instance_map: np.ndarray | None = None
    observations: list = field(default_factory=list)
    T_map_rect: np.ndarray | None = None


class _NoDetector:
    """`Detector` that finds nothing (real runs without a segmentation model): every pixel is background."""

    simulated = False
    needs_full_resolution = False
    description = "none (no detector: every pixel is background)"

    def detect(self, image_rgb: np.ndarray, context: DetectionContext | None = None) -> list[Detection]:
        return []


def make_stereo_matcher(cfg: PerceptionConfig, fx_px: float, baseline_m: float) -> StereoMatcher:
    """The configured matcher for a rectified pair with focal length fx_px (processing resolution)."""
    if cfg.matcher == "sgbm":
        return SgbmMatcher(cfg.sgbm, fx_px, baseline_m)
    return OnnxStereoMatcher(cfg.onnx_stereo)


def make_detector(cfg: PerceptionConfig) -> Detector:
    """The configured detector: "oracle" (SIMULATED), "model"/"yolo" (the ONNX model at yolo.model_path, its
    contract checked now, before anything moves) or "none"."""
    if cfg.detector == "oracle":
        detector = OracleDetector(cfg.oracle)
        if cfg.oracle_profile != DEFAULT_PROFILE:  # every output names a non-default noise model (run.json, report)
            detector.description = detector.description.replace("noise model", f"noise model, profile "
                                                                 f"{cfg.oracle_profile!r}")
        return detector
    if cfg.detector in ("model", "yolo"):
        return YoloSegDetector(cfg.yolo)
    return _NoDetector()


def detector_description(detector: Detector) -> str:
    """Which detector ran, in words for run.json, the report and the Detections messages: "oracle (SIMULATED
    ...)", "model PATH (YOLO-seg ...)" or "none (...)"; a detector without a `description` by its type."""
    return str(getattr(detector, "description", type(detector).__name__))


class Perception:
    """Turns each `StereoFrame` into a `PerceptionResult` (see `process`). Not thread-safe: one per thread.

    stereo_model: calib.stereo_model.StereoModel (rectify_pair, rectify_labels, rectified_intrinsics,
    baseline_m, T_left_leftrect). matcher/detector override the configured ones (tests, custom models)."""

    def __init__(self, cfg: PerceptionConfig, stereo_model, matcher: StereoMatcher | None = None,
                 detector: Detector | None = None):
        self.cfg = cfg
        self.stereo_model = stereo_model
        self.intrinsics = stereo_model.rectified_intrinsics(cfg.width, cfg.height)
        self.full_width = int(stereo_model.rectified_intrinsics().width)
        self.baseline_m = float(stereo_model.baseline_m)
        self.matcher = matcher or make_stereo_matcher(cfg, self.intrinsics.fx, self.baseline_m)
        self.detector = detector or make_detector(cfg)
        self.rectifier = Rectifier(stereo_model, cfg.width, cfg.height, cfg.rectify_method)
        # score -> P(real) of this detector (score_calibration.py), None = uncalibrated
        self.calibration = None
        if cfg.observation.calibrate_scores:
            self.calibration = load_calibration(calibration_key(cfg.detector, cfg.oracle_profile, cfg.yolo.model_path))
        # rectified left frame -> raw left optical frame (the rectification rotation R^T)
        self.T_left_leftrect = np.asarray(getattr(stereo_model, "T_left_leftrect", np.eye(4)), dtype=np.float64)

    def process(self, frame: StereoFrame) -> PerceptionResult:
        """Rectify to cfg.size (rectify.py), match, detect, rasterize and lift.

        The cloud is in the map frame: p_map = frame.T_map_cam @ T_left_leftrect @ p_rect, p_rect back-projected
        with the rectified intrinsics of the processing resolution (P, not the raw K)."""
        cfg = self.cfg
        size = cfg.size
        sm = self.stereo_model
        t = {}
        t0 = time.perf_counter()
        full_for_detector = bool(getattr(self.detector, "needs_full_resolution", False))
        pair = self.rectifier.rectify(frame.left, frame.right, full_left=full_for_detector,
                                      right_rgb=bool(getattr(self.matcher, "needs_color", True)))
        left, right, left_full = pair.left, pair.right, pair.left_full
        ids_rect = None
        if frame.instance_ids is not None:
            ids_rect = sm.rectify_labels(frame.instance_ids, size)
        t1 = time.perf_counter()
        t["rectify"] = t1 - t0

        disparity = self.matcher.compute(left, right)
        if disparity.shape != left.shape[:2]:
            raise FrameError(f"stereo matcher returned disparity {disparity.shape}, expected {left.shape[:2]}")
        depth = disparity_to_depth(disparity, self.intrinsics.fx, self.baseline_m)
        t2 = time.perf_counter()
        t["stereo"] = t2 - t1

        k = self.intrinsics
        context = DetectionContext(depth_m=depth, instance_ids=ids_rect, instance_classes=frame.instance_classes,
                                   fx=k.fx, fy=k.fy, cx=k.cx, cy=k.cy, full_width=self.full_width)
        if full_for_detector:
            fh, fw = left_full.shape[:2]
            sx, sy = size[0] / fw, size[1] / fh
            detections = [d.scaled(sx, sy, size[0], size[1]) for d in self.detector.detect(left_full, None)]
        else:
            detections = self.detector.detect(left, context)
        detections.sort(key=lambda d: -d.score)
        t3 = time.perf_counter()
        t["detection"] = t3 - t2

        co = cfg.cloud
        class_map, conf_map, instance_map = rasterize_detections(detections, size[0], size[1], co.background_class,
                                                      co.background_confidence)
        T_map_rect = frame.T_map_cam @ self.T_left_leftrect
        cloud = lift_semantic_cloud(depth, class_map, conf_map, k, T_map_rect, co)
        cloud.stamp_ns, cloud.capture_id, cloud.simulated = frame.stamp_ns, frame.capture_id, frame.simulated
        observations = place_detections(detections, disparity, k, self.baseline_m, T_map_rect, cfg.observation,
                                        self.calibration)
        t4 = time.perf_counter()
        t["lifting"] = t4 - t3
        t["total"] = t4 - t0
        return PerceptionResult(frame.capture_id, frame.stamp_ns, detections, cloud, t, left, disparity, depth,
                                class_map, conf_map, k,
                                simulated=frame.simulated or bool(getattr(self.detector, "simulated", False)),
                                instance_map=instance_map, observations=observations, T_map_rect=T_map_rect)
