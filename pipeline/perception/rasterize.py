"""Rasterize instance masks into per-pixel class and confidence maps (UPSTREAM §7.4, fixed as in §7.5)."""
from __future__ import annotations

import numpy as np

from pipeline.perception.detection import BACKGROUND, Detection, integer_box


def rasterize_detections(detections: list[Detection], width: int, height: int,
                         background_class: int = BACKGROUND, background_confidence: float = 0.3
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(class_map int32, confidence_map float32, instance_map int32) of size height x width.

    The maps start as (background_class, background_confidence, -1). Instances are written in ascending
    score (a stable sort, so equal scores keep their list order), so where masks overlap the highest score
    wins. Each detection covers its integer box (floor x1/y1, ceil x2/y2, clamped); pixel (u, v) in the box
    takes mask[floor((v - y1) * mh / (y2 - y1)), floor((u - x1) * mw / (x2 - x1))] (nearest lookup, so a mask
    of another resolution than the box still applies); no mask = the whole box. instance_map holds the index
    of the winning detection in `detections`.
    """
    class_map = np.full((height, width), background_class, np.int32)
    conf_map = np.full((height, width), background_confidence, np.float32)
    inst_map = np.full((height, width), -1, np.int32)
    order = sorted(range(len(detections)), key=lambda i: detections[i].score)
    for i in order:
        det = detections[i]
        x1, y1, x2, y2 = integer_box(det.box_xyxy, width, height)
        if x2 <= x1 or y2 <= y1:
            continue
        if det.mask is None:
            on = np.ones((y2 - y1, x2 - x1), bool)
        else:
            mh, mw = det.mask.shape
            if mh == 0 or mw == 0:
                continue
            rows = ((np.arange(y1, y2) - y1) * mh) // (y2 - y1)
            cols = ((np.arange(x1, x2) - x1) * mw) // (x2 - x1)
            on = det.mask[np.ix_(rows, cols)].astype(bool)
        class_map[y1:y2, x1:x2][on] = det.class_id
        conf_map[y1:y2, x1:x2][on] = det.score
        inst_map[y1:y2, x1:x2][on] = i
    return class_map, conf_map, inst_map
