"""Perception: rectified stereo depth, symptom instance segmentation, semantic point cloud.

Public API: StereoFrame, Perception/PerceptionConfig/PerceptionResult, SemanticCloud, CloudOptions,
SgbmMatcher/SgbmOptions, OnnxStereoMatcher/OnnxStereoOptions, YoloSegDetector/YoloSegOptions,
OracleDetector/OracleOptions (SIMULATED), Detection, Rectifier, rasterize_detections, lift_semantic_cloud.
"""
from pipeline.perception.cloud import CloudOptions, SemanticCloud, lift_semantic_cloud
from pipeline.perception.detection import BACKGROUND, CANKER, SHEPHERDS_CROOK, Detection, DetectionContext, Detector
from pipeline.perception.errors import FrameError, ModelContractError, ModelFileError, PerceptionError
from pipeline.perception.frame import StereoFrame
from pipeline.perception.onnx_stereo import OnnxStereoMatcher, OnnxStereoOptions
from pipeline.perception.oracle import OracleDetector, OracleOptions
from pipeline.perception.config import PerceptionConfig
from pipeline.perception.perception import (Perception, PerceptionResult, detector_description, make_detector,
                                            make_stereo_matcher)
from pipeline.perception.rasterize import rasterize_detections
from pipeline.perception.rectify import RectifiedPair, Rectifier
from pipeline.perception.sgbm import SgbmMatcher, SgbmOptions
from pipeline.perception.stereo import StereoMatcher, disparity_to_depth, filter_speckles
from pipeline.perception.yolo_seg import YoloSegDetector, YoloSegOptions

__all__ = [
    "BACKGROUND", "CANKER", "SHEPHERDS_CROOK", "CloudOptions", "Detection", "DetectionContext", "Detector",
    "FrameError", "ModelContractError", "ModelFileError", "OnnxStereoMatcher", "OnnxStereoOptions",
    "OracleDetector", "OracleOptions", "Perception", "PerceptionConfig", "PerceptionError", "PerceptionResult",
    "RectifiedPair", "Rectifier", "detector_description", "make_detector", "make_stereo_matcher",
    "SemanticCloud", "SgbmMatcher", "SgbmOptions", "StereoFrame", "StereoMatcher", "YoloSegDetector",
    "YoloSegOptions", "disparity_to_depth", "filter_speckles", "lift_semantic_cloud", "rasterize_detections",
]
