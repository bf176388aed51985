"""Bus messages of the map: the grid's summary and voxel list as `bus.messages` protobufs."""
from __future__ import annotations

import numpy as np

from bus import messages
from pipeline.mapping.grid import MapSummary, VoxelList


def _vec3(v) -> messages.Vector3:
    return messages.Vector3(x=float(v[0]), y=float(v[1]), z=float(v[2]))


def summary_message(summary: MapSummary, stamp_ns: int, viewpoint: int = 0) -> messages.MapSummary:
    """MapSummary protobuf (counts, coverage in [0,1], symptom clusters) of `SemanticOccupancyGrid.summary()`."""
    return messages.MapSummary(
        stamp_ns=int(stamp_ns), viewpoint=int(viewpoint), resolution_m=summary.resolution_m,
        roi_min=_vec3(summary.roi_min), roi_max=_vec3(summary.roi_max), occupied=summary.occupied,
        free=summary.free, unknown=summary.unknown, coverage=summary.coverage,
        clusters=[messages.SymptomCluster(class_id=c.class_id, centroid=_vec3(c.centroid), voxel_count=c.voxel_count,
                                          mean_confidence=c.mean_confidence, max_confidence=c.max_confidence)
                  for c in summary.clusters],
        points_integrated=summary.points_integrated)


def voxel_list_message(vl: VoxelList, stamp_ns: int) -> messages.VoxelList:
    """VoxelList protobuf: float32 xyz centres, int8 class ids, float32 confidences (little-endian bytes)."""
    return messages.VoxelList(stamp_ns=int(stamp_ns), resolution_m=vl.resolution_m,
                              centers=np.ascontiguousarray(vl.centers, dtype="<f4").tobytes(),
                              class_ids=np.ascontiguousarray(vl.class_ids, dtype=np.int8).tobytes(),
                              confidences=np.ascontiguousarray(vl.confidences, dtype="<f4").tobytes())
