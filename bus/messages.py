"""The message contract: our own protobuf messages plus Foxglove's well-known schemas we use.

Import messages from here (`from bus.messages import JointState, RawImage`), never from the generated module.
"""
from __future__ import annotations

from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.PackedElementField_pb2 import PackedElementField
from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud
from foxglove_schemas_protobuf.Pose_pb2 import Pose
from foxglove_schemas_protobuf.PosesInFrame_pb2 import PosesInFrame
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

from bus.generated.blightscout.messages_pb2 import (
    ArmFault,
    ArmGoal,
    ArmGoalResult,
    ArmStatus,
    Candidate,
    CaptureReply,
    CaptureRequest,
    ClassMetrics,
    Counter,
    Detection,
    Detections,
    JointState,
    JointTrajectory,
    MapSummary,
    Metrics,
    NodeStatus,
    PhaseTiming,
    SimTruth,
    StereoCapture,
    SymptomCluster,
    TrajectoryPoint,
    Vector3,
    ViewpointPlan,
    VoxelList,
)

#: Every top-level message type that may travel on a topic, by its full protobuf name.
MESSAGE_TYPES = {
    cls.DESCRIPTOR.full_name: cls
    for cls in (
        JointState, ArmGoal, ArmGoalResult, ArmStatus, ArmFault, CaptureRequest, CaptureReply, StereoCapture,
        Detections, MapSummary, VoxelList, ViewpointPlan, Metrics, NodeStatus,
        RawImage, CompressedImage, CameraCalibration, PointCloud, FrameTransforms, FrameTransform, SceneUpdate,
        PosesInFrame, Log,
    )
}

__all__ = [name for name in dir() if name[0].isupper()]
