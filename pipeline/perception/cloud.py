"""Semantic point cloud: every pixel of the processing image lifted to the map frame with its class and
confidence, or flagged as a free-space-only ray (UPSTREAM §6.3, fixing §9.15 and §9.17)."""
from __future__ import annotations

from dataclasses import dataclass

import numba
from robot_model import kernel_cache  # noqa: F401 - before the kernels: their cache is shared by checkouts
import numpy as np

from pipeline.perception.config import CloudOptions


@dataclass
class SemanticCloud:
    """Labelled points in the map frame (metres).

    points_map (N, 3) float64; class_ids (N,) int32 (-1 background); confidences (N,) float32;
    free_only (N,) bool: True = the ray origin -> point is free space and the point is NOT an obstacle
    (no disparity, or beyond max_range_m; such points lie at max_range_m along their pixel ray and carry the
    background class and confidence);
    origin_map (3,): the left camera centre in the map frame (where every ray starts);
    pixel_index (N,) int64: flat index v * width + u of each point's pixel in the processing image.
    """

    points_map: np.ndarray
    class_ids: np.ndarray
    confidences: np.ndarray
    free_only: np.ndarray
    origin_map: np.ndarray
    frame_id: str = "map"
    stamp_ns: int = 0
    capture_id: int = 0
    simulated: bool = False
    pixel_index: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.points_map)

    def occupied(self) -> SemanticCloud:
        """Only the measured (occupied-endpoint) points."""
        k = ~self.free_only
        return SemanticCloud(self.points_map[k], self.class_ids[k], self.confidences[k], self.free_only[k],
                             self.origin_map, self.frame_id, self.stamp_ns, self.capture_id, self.simulated,
                             None if self.pixel_index is None else self.pixel_index[k])


@numba.njit(cache=True, nogil=True)
def _lift_kernel(z, cls, conf, fx, fy, cx, cy, stride, max_range, R, t, free_rays_for_unmeasured,
                 drop_unmeasured_detections, background_class, background_confidence):
    """Two passes over the strided pixels: count the kept ones, then back-project and transform them."""
    h, w = z.shape
    keep_count = 0
    for v in range(0, h, stride):
        for u in range(0, w, stride):
            d = z[v, u]
            if d > 0 and np.isfinite(d):
                keep_count += 1
            elif free_rays_for_unmeasured and not (drop_unmeasured_detections and cls[v, u] != background_class):
                keep_count += 1
    pts = np.empty((keep_count, 3), np.float64)
    out_cls = np.empty(keep_count, np.int32)
    out_conf = np.empty(keep_count, np.float32)
    free = np.empty(keep_count, np.bool_)
    index = np.empty(keep_count, np.int64)
    k = 0
    for v in range(0, h, stride):
        for u in range(0, w, stride):
            d = z[v, u]
            measured = d > 0 and np.isfinite(d)
            if not measured and not (free_rays_for_unmeasured
                                     and not (drop_unmeasured_detections and cls[v, u] != background_class)):
                continue
            rx = (u - cx) / fx
            ry = (v - cy) / fy
            norm = np.sqrt(rx * rx + ry * ry + 1.0)
            if measured and d * norm <= max_range:
                zz = np.float64(d)
                free[k] = False
                out_cls[k] = cls[v, u]
                out_conf[k] = conf[v, u]
            else:  # a free-only ray ending at max_range along the pixel's line of sight
                zz = max_range / norm
                free[k] = True
                out_cls[k] = background_class
                out_conf[k] = background_confidence
            x, y = rx * zz, ry * zz
            for i in range(3):
                pts[k, i] = R[i, 0] * x + R[i, 1] * y + R[i, 2] * zz + t[i]
            index[k] = v * w + u
            k += 1
    return pts, out_cls, out_conf, free, index


def lift_semantic_cloud(depth_m: np.ndarray, class_map: np.ndarray, conf_map: np.ndarray, intrinsics,
                        T_map_rect: np.ndarray, options: CloudOptions) -> SemanticCloud:
    """Back-project every (strided) pixel of the rectified processing image into the map frame.

    A pixel (u, v) with depth Z (m, along the rectified optical axis) is p_rect = Z * ((u - cx)/fx, (v - cy)/fy, 1)
    with the RECTIFIED intrinsics at this resolution (`intrinsics` has fx, fy, cx, cy), then
    p_map = T_map_rect @ p_rect. A pixel with no depth (NaN) or with range |p_rect| > max_range_m becomes a
    free-only point at max_range_m along its ray (never an occupied endpoint) with the background label;
    unmeasured pixels inside an instance are dropped when `drop_unmeasured_detections`.
    """
    T = np.asarray(T_map_rect, dtype=np.float64)
    pts, cls, conf, free, index = _lift_kernel(
        np.ascontiguousarray(depth_m, dtype=np.float32), np.ascontiguousarray(class_map, dtype=np.int32),
        np.ascontiguousarray(conf_map, dtype=np.float32), float(intrinsics.fx), float(intrinsics.fy),
        float(intrinsics.cx), float(intrinsics.cy), int(options.stride_px), float(options.max_range_m),
        np.ascontiguousarray(T[:3, :3]), np.ascontiguousarray(T[:3, 3]), bool(options.free_rays_for_unmeasured),
        bool(options.drop_unmeasured_detections), int(options.background_class),
        np.float32(options.background_confidence))
    return SemanticCloud(points_map=pts, class_ids=cls, confidences=conf, free_only=free,
                         origin_map=T[:3, 3].copy(), pixel_index=index)
