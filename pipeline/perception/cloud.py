"""Semantic point cloud: every pixel of the processing image lifted to the map frame with its class and
confidence, or flagged as a free-space-only ray (UPSTREAM §6.3, fixing §9.15 and §9.17)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.perception.detection import BACKGROUND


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


_RAY_CACHE: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}


def pixel_rays(fx: float, fy: float, cx: float, cy: float, width: int, height: int, stride: int
               ) -> tuple[np.ndarray, np.ndarray]:
    """(rays (h', w', 3) with z = 1: ((u - cx)/fx, (v - cy)/fy, 1), their norms (h', w')) for the pixel
    centres u, v = 0, stride, 2*stride, ... (cached per geometry)."""
    key = (fx, fy, cx, cy, width, height, stride)
    hit = _RAY_CACHE.get(key)
    if hit is None:
        u = (np.arange(0, width, stride) - cx) / fx
        v = (np.arange(0, height, stride) - cy) / fy
        rays = np.empty((len(v), len(u), 3))
        rays[..., 0] = u[None, :]
        rays[..., 1] = v[:, None]
        rays[..., 2] = 1.0
        hit = (rays, np.linalg.norm(rays, axis=2))
        if len(_RAY_CACHE) > 8:
            _RAY_CACHE.clear()
        _RAY_CACHE[key] = hit
    return hit


def lift_semantic_cloud(depth_m: np.ndarray, class_map: np.ndarray, conf_map: np.ndarray, intrinsics,
                        T_map_rect: np.ndarray, options: CloudOptions) -> SemanticCloud:
    """Back-project every (strided) pixel of the rectified processing image into the map frame.

    A pixel (u, v) with depth Z (m, along the rectified optical axis) is p_rect = Z * ((u - cx)/fx, (v - cy)/fy, 1)
    with the RECTIFIED intrinsics at this resolution (`intrinsics` has fx, fy, cx, cy, width, height), then
    p_map = T_map_rect @ p_rect. A pixel with no depth (NaN) or with range |p_rect| > max_range_m becomes a
    free-only point at max_range_m along its ray (never an occupied endpoint); unmeasured pixels inside an
    instance are dropped when `drop_unmeasured_detections`.
    """
    s = options.stride_px
    z = depth_m[::s, ::s]
    cls = class_map[::s, ::s]
    conf = conf_map[::s, ::s]
    rays, norms = pixel_rays(intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy,
                             intrinsics.width, intrinsics.height, s)
    measured = np.isfinite(z) & (z > 0)
    with np.errstate(invalid="ignore"):
        in_range = measured & (z * norms <= options.max_range_m)
    beyond = measured & ~in_range
    unmeasured = ~measured
    keep = in_range | beyond
    if options.free_rays_for_unmeasured:
        unmeasured_kept = unmeasured
        if options.drop_unmeasured_detections:
            unmeasured_kept = unmeasured & (cls == options.background_class)
        keep |= unmeasured_kept
    # depth along each kept ray: measured Z, or the Z that puts the point at max_range_m
    z_kept = np.where(in_range, z, options.max_range_m / norms)[keep]
    p_rect = rays[keep] * z_kept[:, None]
    R, t = T_map_rect[:3, :3], T_map_rect[:3, 3]
    points_map = p_rect @ R.T + t
    free_only = ~in_range[keep]
    # a free-only ray says nothing about classes: it carries the background label
    class_ids = np.where(free_only, options.background_class, cls[keep]).astype(np.int32)
    confidences = np.where(free_only, options.background_confidence, conf[keep]).astype(np.float32)
    vv, uu = np.nonzero(keep)
    pixel_index = (vv * s).astype(np.int64) * intrinsics.width + uu * s
    return SemanticCloud(points_map=points_map, class_ids=class_ids, confidences=confidences, free_only=free_only,
                         origin_map=np.array(t, dtype=np.float64), pixel_index=pixel_index)
