"""Perception: rectified stereo depth, symptom instance segmentation, semantic point cloud.

Public API: StereoFrame, Perception/PerceptionConfig/PerceptionResult, SemanticCloud, CloudOptions,
SgbmMatcher/SgbmOptions, OnnxStereoMatcher/OnnxStereoOptions, YoloSegDetector/YoloSegOptions,
OracleDetector/OracleOptions (SIMULATED), Detection, Rectifier, rasterize_detections, lift_semantic_cloud.

The names are loaded on first use (PEP 562): importing the options of [perception]
(`pipeline.perception.config`, which every command's start-up reads) does not import the cloud's numba kernels.
"""
from __future__ import annotations

from pipeline.lazy_exports import lazy_exports

#: exported name -> the submodule that defines it
_EXPORTS = {
    **dict.fromkeys(["SemanticCloud", "lift_semantic_cloud"], "pipeline.perception.cloud"),
    **dict.fromkeys(["CloudOptions", "PerceptionConfig"], "pipeline.perception.config"),
    **dict.fromkeys(["BACKGROUND", "CANKER", "SHEPHERDS_CROOK", "Detection", "DetectionContext", "Detector"],
                    "pipeline.perception.detection"),
    **dict.fromkeys(["FrameError", "ModelContractError", "ModelFileError", "PerceptionError"],
                    "pipeline.perception.errors"),
    "StereoFrame": "pipeline.perception.frame",
    **dict.fromkeys(["OnnxStereoMatcher", "OnnxStereoOptions"], "pipeline.perception.onnx_stereo"),
    **dict.fromkeys(["OracleDetector", "OracleOptions"], "pipeline.perception.oracle"),
    **dict.fromkeys(["Perception", "PerceptionResult", "detector_description", "make_detector",
                     "make_stereo_matcher"], "pipeline.perception.perception"),
    "rasterize_detections": "pipeline.perception.rasterize",
    **dict.fromkeys(["RectifiedPair", "Rectifier"], "pipeline.perception.rectify"),
    **dict.fromkeys(["SgbmMatcher", "SgbmOptions"], "pipeline.perception.sgbm"),
    **dict.fromkeys(["StereoMatcher", "disparity_to_depth", "filter_speckles"], "pipeline.perception.stereo"),
    **dict.fromkeys(["YoloSegDetector", "YoloSegOptions"], "pipeline.perception.yolo_seg"),
}

__all__ = list(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())
