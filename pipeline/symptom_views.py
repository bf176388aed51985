"""Per-view symptom observations: where each detection was in 3D, how sure, and an image crop of it.

The map's clusters say where the symptoms are; this keeps, for the grower's report, which views saw each one
and the best picture of it. Each detection's 3D position is the median of its mask pixels' depths
back-projected with the rectified intrinsics and moved into the map frame.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass
class SymptomObservation:
    viewpoint: int
    class_id: int
    class_name: str
    score: float
    position_map: np.ndarray       # (3,) metres, map frame
    crop_png: bytes                # RGB crop around the detection (PNG), from the rectified left image
    simulated: bool


class SymptomViews:
    """Collects observations view by view; `for_cluster` finds the ones that belong to a map cluster."""

    def __init__(self, crop_margin_px: int = 12, crop_min_px: int = 96):
        self.observations: list[SymptomObservation] = []
        self.crop_margin_px = crop_margin_px
        self.crop_min_px = crop_min_px

    def add(self, viewpoint: int, res, T_map_rect: np.ndarray | None = None) -> None:
        """Add the detections of one PerceptionResult (its depth_m, intrinsics and left_rect)."""
        if not res.detections:
            return
        if T_map_rect is None:
            T_map_rect = getattr(res, "T_map_rect", None)
        if T_map_rect is None:
            return
        h, w = res.depth_m.shape
        k = res.intrinsics
        for d in res.detections:
            x1, y1, x2, y2 = (int(round(v)) for v in d.box_xyxy)
            x1, y1, x2, y2 = max(0, x1), max(0, y1), min(w, x2), min(h, y2)
            if x2 <= x1 or y2 <= y1:
                continue
            depth = res.depth_m[y1:y2, x1:x2]
            mask = np.ones_like(depth, dtype=bool)
            if d.mask is not None and d.mask.shape == depth.shape:
                mask = d.mask.astype(bool)
            vv, uu = np.nonzero(mask & np.isfinite(depth) & (depth > 0))
            if len(uu) == 0:
                continue
            z = np.median(depth[vv, uu])
            u, v = float(np.median(uu + x1)), float(np.median(vv + y1))
            p_rect = np.array([(u - k.cx) * z / k.fx, (v - k.cy) * z / k.fy, z, 1.0])
            p_map = (T_map_rect @ p_rect)[:3]
            self.observations.append(SymptomObservation(
                viewpoint, int(d.class_id), d.class_name, float(d.score), p_map,
                self._crop(res.left_rect, (x1, y1, x2, y2)), bool(getattr(d, "simulated", False))))

    def _crop(self, rgb: np.ndarray, box: tuple[int, int, int, int]) -> bytes:
        x1, y1, x2, y2 = box
        h, w = rgb.shape[:2]
        mgn = self.crop_margin_px
        crop = rgb[max(0, y1 - mgn):min(h, y2 + mgn), max(0, x1 - mgn):min(w, x2 + mgn)]
        scale = max(1.0, self.crop_min_px / max(1, min(crop.shape[:2])))
        if scale > 1:
            crop = cv2.resize(crop, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
        ok, png = cv2.imencode(".png", cv2.cvtColor(crop, cv2.COLOR_RGB2BGR))
        return png.tobytes() if ok else b""

    def for_cluster(self, class_id: int, centroid: np.ndarray, radius_m: float) -> list[SymptomObservation]:
        """Observations of `class_id` within radius_m of a cluster centroid, best score first."""
        c = np.asarray(centroid, dtype=np.float64)
        near = [o for o in self.observations
                if o.class_id == class_id and np.linalg.norm(o.position_map - c) <= radius_m]
        return sorted(near, key=lambda o: -o.score)
