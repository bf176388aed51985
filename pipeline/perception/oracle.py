"""SIMULATED detector: instance segmentation read from the renderer's ground-truth instance ids, degraded by a
documented noise model. It only works on simulated captures and everything it outputs is flagged simulated.

Noise model (per capture, per symptom instance visible in the rectified processing image):

    n   = visible pixels of the instance, counted in full-resolution rectified pixels
          (n_proc * (full_width / width)^2), so the model does not depend on the processing resolution
    z   = median stereo depth over the instance's pixels (m); `unmeasured_depth_m` when stereo has none
    th  = viewing angle: angle between the optical axis and the line of sight to the instance's centroid
    q   = size(n) * distance(z) * angle(th)                                   observation quality in [0, 1]
          size(n)     = n / (n + pixels_half)
          distance(z) = 1 / (1 + exp((z - distance_half_m) / distance_width_m))
          angle(th)   = cos(th) ** angle_exponent
    P(detected)  = p_max(class) * q ** detect_quality_exponent
          p_max(class) = p_detect_max_by_class[class] when that tuple is given (index = class id: a network
                         finds cankers far more often than thin crooks), else p_detect_max
    confidence   = clip(conf_min + (conf_max - conf_min) * q + N(0, conf_sigma), conf_min, conf_max)
    P(wrong class) = confusion_max * (1 - q)      (the other symptom class is reported)
    mask = the instance's visible pixels (box = their tight bounding box)

So a close, central, well-visible symptom (0.4 m, 2000 px) is detected with P ~ 0.9 at confidence ~ 0.9, while
a single far view (0.9 m, 400 px) is detected with P ~ 0.4 at confidence ~ 0.4: uncertain until seen again.

False positives on bark: Poisson(fp_rate_per_image) blobs per capture, each a disc of radius fp_radius_px
(full-resolution px) around a random pixel with stereo depth that belongs to no symptom instance (bark,
branches, leaves), restricted to such pixels, with a random symptom class and confidence
U(conf_min, fp_conf_max).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pipeline.perception.detection import (CANKER, DEFAULT_CLASS_NAMES, SHEPHERDS_CROOK, Detection,
                                           DetectionContext)
from pipeline.perception.errors import PerceptionError


@dataclass
class OracleOptions:
    """Options of the SIMULATED `OracleDetector` (TOML section [perception.oracle]); see the module docstring
    for the equations each field enters."""

    seed: int = 0
    symptom_classes: tuple[int, ...] = (SHEPHERDS_CROOK, CANKER)
    min_visible_px: int = 4  # in processing-resolution pixels: fewer is never detected
    pixels_half: float = 150.0
    distance_half_m: float = 0.8
    distance_width_m: float = 0.1
    angle_exponent: float = 4.0
    unmeasured_depth_m: float = 1.0
    p_detect_max: float = 0.97
    p_detect_max_by_class: tuple[float, ...] = ()  # empty: p_detect_max for every class
    detect_quality_exponent: float = 0.5
    conf_min: float = 0.3
    conf_max: float = 0.95
    conf_sigma: float = 0.05
    confusion_max: float = 0.1
    fp_rate_per_image: float = 0.3
    fp_radius_px: float = 12.0
    fp_conf_max: float = 0.45

    def __post_init__(self) -> None:
        self.symptom_classes = tuple(int(c) for c in self.symptom_classes)
        self.p_detect_max_by_class = tuple(float(p) for p in self.p_detect_max_by_class)
        if self.p_detect_max_by_class:
            if len(self.p_detect_max_by_class) <= max(self.symptom_classes):
                raise ValueError(f"p_detect_max_by_class: needs one value per class id 0..{max(self.symptom_classes)}"
                                 f", got {list(self.p_detect_max_by_class)}")
            if not all(0.0 <= p <= 1.0 for p in self.p_detect_max_by_class):
                raise ValueError(f"p_detect_max_by_class: each must be in [0, 1], got "
                                 f"{list(self.p_detect_max_by_class)}")
        if not self.symptom_classes:
            raise ValueError("symptom_classes: must name at least one class id")
        for name in ("pixels_half", "distance_half_m", "distance_width_m", "unmeasured_depth_m",
                     "detect_quality_exponent", "fp_radius_px"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: must be > 0, got {getattr(self, name)}")
        for name in ("angle_exponent", "conf_sigma", "fp_rate_per_image"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name}: must be >= 0, got {getattr(self, name)}")
        for name in ("p_detect_max", "confusion_max", "conf_min", "conf_max", "fp_conf_max"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name}: must be in [0, 1], got {getattr(self, name)}")
        if not self.conf_min <= self.conf_max:
            raise ValueError(f"conf_min, conf_max: must satisfy conf_min <= conf_max, got {self.conf_min}, "
                             f"{self.conf_max}")
        if not self.conf_min <= self.fp_conf_max:
            raise ValueError(f"fp_conf_max: must be >= conf_min ({self.conf_min}), got {self.fp_conf_max}")
        if self.min_visible_px < 1:
            raise ValueError(f"min_visible_px: must be >= 1, got {self.min_visible_px}")


@dataclass(frozen=True)
class OracleObservation:
    """What the noise model saw of one instance (for tests and logs): n full-res px, z m, angle rad, quality."""

    instance_id: int
    class_id: int
    visible_px_full: float
    distance_m: float
    angle_rad: float
    quality: float


class OracleDetector:
    """SIMULATED `Detector`: ground-truth instance masks from the renderer plus the module's noise model.

    detect() needs a DetectionContext with the rectified `instance_ids` (processing resolution),
    `instance_classes`, stereo `depth_m` and the intrinsics; a capture without instance ids raises
    PerceptionError (the oracle cannot run on real images)."""

    simulated = True
    needs_full_resolution = False
    description = "oracle (SIMULATED: the renderer's instance masks plus a noise model, no network)"

    def __init__(self, options: OracleOptions | None = None):
        self.options = options or OracleOptions()
        self._rng = np.random.default_rng(self.options.seed)
        self.last_observations: list[OracleObservation] = []

    def quality(self, visible_px_full: float, distance_m: float, angle_rad: float) -> float:
        """q = size * distance * angle factors in [0, 1] (module docstring)."""
        o = self.options
        size = visible_px_full / (visible_px_full + o.pixels_half)
        x = (distance_m - o.distance_half_m) / o.distance_width_m
        dist = 1.0 / (1.0 + math.exp(min(x, 50.0)))
        ang = max(math.cos(angle_rad), 0.0) ** o.angle_exponent
        return float(size * dist * ang)

    def detection_probability(self, q: float, class_id: int | None = None) -> float:
        """P(detected) of an instance of class `class_id` (None: p_detect_max) at quality q (module docstring)."""
        o = self.options
        p_max = o.p_detect_max_by_class[class_id] if o.p_detect_max_by_class and class_id is not None \
            else o.p_detect_max
        return float(p_max * q ** o.detect_quality_exponent)

    def detect(self, image_rgb: np.ndarray, context: DetectionContext | None = None) -> list[Detection]:
        """SIMULATED detections (flag `simulated` = True) in the processing image's pixel coordinates."""
        o = self.options
        if context is None or context.instance_ids is None or context.instance_classes is None:
            raise PerceptionError("OracleDetector (simulated): the capture carries no instance_ids/"
                                  "instance_classes; the oracle only runs on simulated captures")
        ids = context.instance_ids
        h, w = ids.shape
        if image_rgb is not None and image_rgb.shape[:2] != (h, w):
            raise PerceptionError(f"OracleDetector (simulated): instance_ids {ids.shape} do not match the image "
                                  f"{image_rgb.shape[:2]}")
        depth = context.depth_m
        area_scale = (context.full_width / w) ** 2 if context.full_width else 1.0
        classes = {int(k): int(v) for k, v in context.instance_classes.items()}
        symptom_ids = np.array([i for i, c in classes.items() if c in o.symptom_classes], dtype=np.int64)
        is_symptom = np.isin(ids, symptom_ids) if len(symptom_ids) else np.zeros(ids.shape, bool)
        rng = self._rng
        detections: list[Detection] = []
        self.last_observations = []
        present = np.unique(ids[is_symptom])
        for inst in present:
            ys, xs = np.nonzero(ids == inst)
            if len(xs) < o.min_visible_px:
                continue
            n_full = len(xs) * area_scale
            z = o.unmeasured_depth_m
            if depth is not None:
                zs = depth[ys, xs]
                zs = zs[np.isfinite(zs)]
                if len(zs):
                    z = float(np.median(zs))
            u_c, v_c = float(xs.mean()), float(ys.mean())
            ray = np.array([(u_c - context.cx) / context.fx, (v_c - context.cy) / context.fy, 1.0]) \
                if context.fx > 0 and context.fy > 0 else np.array([0.0, 0.0, 1.0])
            angle = math.acos(1.0 / float(np.linalg.norm(ray)))
            cls = classes[int(inst)]
            q = self.quality(n_full, z, angle)
            self.last_observations.append(OracleObservation(int(inst), cls, n_full, z, angle, q))
            if rng.random() >= self.detection_probability(q, cls):
                continue
            if len(o.symptom_classes) > 1 and rng.random() < o.confusion_max * (1.0 - q):
                others = [c for c in o.symptom_classes if c != cls]
                cls = int(rng.choice(others))
            conf = float(np.clip(o.conf_min + (o.conf_max - o.conf_min) * q + rng.normal(0.0, o.conf_sigma),
                                 o.conf_min, o.conf_max))
            x1, y1, x2, y2 = xs.min(), ys.min(), xs.max() + 1, ys.max() + 1
            mask = ids[y1:y2, x1:x2] == inst
            detections.append(Detection(cls, DEFAULT_CLASS_NAMES.get(cls, f"class_{cls}"), conf,
                                        np.array([x1, y1, x2, y2], dtype=np.float64), mask, simulated=True,
                                        instance_id=int(inst)))
        detections.extend(self._false_positives(is_symptom, depth, w, h, area_scale))
        detections.sort(key=lambda d: -d.score)
        return detections

    def _false_positives(self, is_symptom: np.ndarray, depth: np.ndarray | None, w: int, h: int,
                         area_scale: float) -> list[Detection]:
        o = self.options
        rng = self._rng
        n_fp = int(rng.poisson(o.fp_rate_per_image)) if o.fp_rate_per_image > 0 else 0
        if n_fp == 0 or depth is None:
            return []
        bark = np.isfinite(depth) & ~is_symptom
        cand_v, cand_u = np.nonzero(bark)
        if len(cand_u) == 0:
            return []
        r = max(o.fp_radius_px / math.sqrt(area_scale), 1.0)
        out = []
        for _ in range(n_fp):
            k = rng.integers(len(cand_u))
            uc, vc = int(cand_u[k]), int(cand_v[k])
            x1, x2 = max(int(uc - r), 0), min(int(uc + r) + 1, w)
            y1, y2 = max(int(vc - r), 0), min(int(vc + r) + 1, h)
            yy, xx = np.mgrid[y1:y2, x1:x2]
            mask = ((xx - uc) ** 2 + (yy - vc) ** 2 <= r * r) & bark[y1:y2, x1:x2]
            ys, xs = np.nonzero(mask)
            if len(xs) == 0:
                continue
            mask = mask[ys.min():ys.max() + 1, xs.min():xs.max() + 1]
            box = np.array([x1 + xs.min(), y1 + ys.min(), x1 + xs.max() + 1, y1 + ys.max() + 1], dtype=np.float64)
            cls = int(rng.choice(o.symptom_classes))
            conf = float(rng.uniform(o.conf_min, o.fp_conf_max))
            out.append(Detection(cls, DEFAULT_CLASS_NAMES.get(cls, f"class_{cls}"), conf, box, mask,
                                 simulated=True, instance_id=None))
        return out
