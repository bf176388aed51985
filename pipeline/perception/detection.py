"""`Detection` (one segmented symptom instance in a rectified left image) and the `Detector` protocol."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import cv2
import numpy as np

# Class ids shared with the map (pipeline/mapping): 0 shepherd's crook, 1 canker, -1 background.
SHEPHERDS_CROOK = 0
CANKER = 1
BACKGROUND = -1
DEFAULT_CLASS_NAMES: dict[int, str] = {SHEPHERDS_CROOK: "shepherds_crook", CANKER: "canker"}


def integer_box(box_xyxy: np.ndarray, width: int, height: int) -> tuple[int, int, int, int]:
    """Integer pixel box [x1, x2) x [y1, y2) covering a float xyxy box: floor x1/y1, ceil x2/y2, clamped
    to the image (UPSTREAM §7.4 step 3). An empty box has x2 <= x1 or y2 <= y1."""
    x1 = min(max(int(math.floor(box_xyxy[0])), 0), width)
    y1 = min(max(int(math.floor(box_xyxy[1])), 0), height)
    x2 = min(max(int(math.ceil(box_xyxy[2])), 0), width)
    y2 = min(max(int(math.ceil(box_xyxy[3])), 0), height)
    return x1, y1, x2, y2


@dataclass
class Detection:
    """One instance in an image (pixel coordinates of the image it was detected in).

    box_xyxy: float (4,) = x1, y1, x2, y2 in pixels (x right, y down), clipped to the image.
    mask: bool (y2 - y1, x2 - x1) array covering `integer_box(box_xyxy)` (cropped to the box), or None when
        the detector gives boxes only (the whole box is then the instance).
    simulated: True when the detection comes from the oracle (simulated ground truth plus a noise model).
    """

    class_id: int
    class_name: str
    score: float
    box_xyxy: np.ndarray
    mask: np.ndarray | None = None
    simulated: bool = False
    instance_id: int | None = field(default=None)  # the renderer's instance id (oracle only)

    def scaled(self, sx: float, sy: float, width: int, height: int) -> Detection:
        """The same detection in an image resized by (sx, sy) to width x height: box scaled, ROI mask resized
        with nearest-neighbour interpolation to the new integer box (as the paper's `_scaled` topics do)."""
        box = np.asarray(self.box_xyxy, dtype=np.float64) * np.array([sx, sy, sx, sy])
        box = np.clip(box, 0.0, np.array([width, height, width, height], dtype=np.float64))
        mask = None
        if self.mask is not None:
            x1, y1, x2, y2 = integer_box(box, width, height)
            if x2 > x1 and y2 > y1 and self.mask.size:
                mask = cv2.resize(self.mask.astype(np.uint8), (x2 - x1, y2 - y1),
                                  interpolation=cv2.INTER_NEAREST).astype(bool)
            else:
                mask = np.zeros((max(y2 - y1, 0), max(x2 - x1, 0)), dtype=bool)
        return Detection(self.class_id, self.class_name, self.score, box, mask, self.simulated, self.instance_id)

    def pixel_count(self) -> int:
        """Number of instance pixels (mask pixels, or the box area without a mask)."""
        if self.mask is not None:
            return int(self.mask.sum())
        x1, y1, x2, y2 = self.box_xyxy
        return int(max(x2 - x1, 0) * max(y2 - y1, 0))


@dataclass
class DetectionContext:
    """What a detector may use besides the image, all in the rectified left image it receives.

    depth_m: float32 H x W metric depth from stereo (NaN where unmeasured), or None.
    instance_ids: int32 H x W ground-truth instance ids (-1 = none), simulated captures only.
    instance_classes: {instance_id: class_id} for those ids.
    fx, fy, cx, cy: the rectified intrinsics of this image (pixels).
    full_width: width of the full-resolution rectified image (to express pixel counts resolution-free).
    """

    depth_m: np.ndarray | None = None
    instance_ids: np.ndarray | None = None
    instance_classes: dict[int, int] | None = None
    fx: float = 0.0
    fy: float = 0.0
    cx: float = 0.0
    cy: float = 0.0
    full_width: int = 0


@runtime_checkable
class Detector(Protocol):
    """Finds symptom instances in a rectified left RGB image (uint8 H x W x 3)."""

    needs_full_resolution: bool  # True: run on the full-resolution rectified image; False: on the processing one

    def detect(self, image_rgb: np.ndarray, context: DetectionContext | None = None) -> list[Detection]:
        ...
