"""ONNX Runtime runner for Ultralytics YOLO instance-segmentation exports (PERCEPTION.md §4.1).

Two output layouts:
- YOLO26 end-to-end (NMS-free): `output0` [1, N, 6 + nm] rows = x1, y1, x2, y2 (letterbox px), score,
  class id (float), nm mask coefficients; already top-k and sorted: only a score threshold applies.
- YOLOv8 / YOLO11: `output0` [1, 4 + nc + nm, N] channels-first: cx, cy, w, h, nc class probabilities,
  nm coefficients; class = argmax, then per-class NMS.
Both: `output1` [1, nm, ph, pw] mask prototypes (stride = input size / proto size, 4 for 640 -> 160).
Instance mask = sigmoid(coefficients . prototypes) > mask_threshold, sampled (bilinear, in logit space) at
the centres of the image pixels inside the detection's box, so it comes cropped to the box with the
letterbox padding removed.
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import cv2
import numpy as np

from pipeline.perception.detection import DEFAULT_CLASS_NAMES, Detection, DetectionContext, integer_box
from pipeline.perception.errors import ModelContractError, PerceptionError
from pipeline.perception.letterbox import LetterboxTransform, letterbox
from pipeline.perception.model_classes import describe_class_map, resolve_class_map
from pipeline.perception.onnx_session import describe_io, open_onnx_session

log = logging.getLogger(__name__)

LAYOUTS = ("auto", "end2end", "v8")
EXPECTED_IO = ("expected one input float32 [1, 3, H, W] (e.g. 'images') and two outputs: 'output0' "
               "[1, 300, 6 + nm] (YOLO26 end-to-end) or [1, 4 + nc + nm, N] (YOLOv8/11), and 'output1' "
               "[1, nm, ph, pw] mask prototypes (nm = 32, 160 x 160 for 640 input)")


@dataclass
class YoloSegOptions:
    """Options of `YoloSegDetector` (TOML section [perception.yolo]).

    model_path: the Ultralytics .onnx export.
    score_threshold: minimum class score kept (the paper: 0.3).
    nms_iou: IoU above which a lower-scored box of the same class is suppressed (YOLOv8/11 layout only).
    duplicate_iou: class-agnostic suppression of the same object reported with two classes (YOLO26 top-k runs
        over anchor x class, so one box can appear twice): a box overlapping a higher-scored box of any class
        by IoU >= this is dropped (set `merge_duplicates = false` to keep both).
    merge_duplicates: apply `duplicate_iou`.
    max_detections: cap after thresholding/NMS.
    mask_threshold: probability threshold of the instance masks.
    class_names: the model's classes by index, each a symptom class name ("shepherds_crook"/"crook", "canker")
        or "ignore"; empty = the model's `names` metadata, which must then name exactly crook and canker
        (model_classes.py). Either way detections carry the map's class ids (0 crook, 1 canker).
    layout: "auto" (metadata `end2end`, else the output shape), "end2end" or "v8".
    input_width, input_height: letterbox size for models with dynamic H, W (ignored for fixed-size models).
    pad_value: letterbox padding grey level (Ultralytics: 114).
    intra_op_threads: ONNX Runtime threads.
    full_resolution: run on the full-resolution rectified left image (True, as the paper) or on the
        processing-resolution one (False, cheaper letterboxing; the model input is usually smaller anyway).
    class_score_thresholds, class_mask_thresholds: per map class (index 0 shepherd's crook, 1 canker) the
        score / mask threshold that replaces score_threshold / mask_threshold for that class. Empty = the
        model's own calibration when its metadata carries one (keys `class_score_thresholds` /
        `class_mask_thresholds`, a JSON list in the same order, crook then canker: the shipped simulation network's, chosen
        on tuning trees, MODEL_CARD.md), else the single value for every class. A network under-confident on
        one class (the shipped one on thin crooks) keeps its other class's precision this way.
    """

    model_path: str = ""
    score_threshold: float = 0.3
    nms_iou: float = 0.45
    duplicate_iou: float = 0.9
    merge_duplicates: bool = True
    max_detections: int = 300
    mask_threshold: float = 0.5
    class_names: tuple[str, ...] = ()
    layout: str = "auto"
    input_width: int = 640
    input_height: int = 640
    pad_value: int = 114
    intra_op_threads: int = 2
    full_resolution: bool = True
    class_score_thresholds: tuple[float, ...] = ()
    class_mask_thresholds: tuple[float, ...] = ()
    tiles: int = 1
    tile_overlap: float = 0.15

    def __post_init__(self) -> None:
        for name in ("score_threshold", "nms_iou", "duplicate_iou", "mask_threshold"):
            v = getattr(self, name)
            if not 0.0 < v <= 1.0:
                raise ValueError(f"{name}: must be in (0, 1], got {v}")
        if self.mask_threshold >= 1.0:
            raise ValueError(f"mask_threshold: must be < 1, got {self.mask_threshold}")
        if self.layout not in LAYOUTS:
            raise ValueError(f"layout: must be one of {LAYOUTS}, got {self.layout!r}")
        if self.max_detections < 1:
            raise ValueError(f"max_detections: must be >= 1, got {self.max_detections}")
        for name in ("input_width", "input_height"):
            v = getattr(self, name)
            if v < 32 or v % 32:
                raise ValueError(f"{name}: must be a multiple of 32 >= 32, got {v}")
        if not 0 <= self.pad_value <= 255:
            raise ValueError(f"pad_value: must be in [0, 255], got {self.pad_value}")
        if not isinstance(self.tiles, int) or not 1 <= self.tiles <= 4:
            raise ValueError(f"tiles: must be an integer in [1, 4], got {self.tiles!r}")
        if not 0.0 <= self.tile_overlap < 1.0:
            raise ValueError(f"tile_overlap: must be in [0, 1), got {self.tile_overlap!r}")
        if self.intra_op_threads < 1:
            raise ValueError(f"intra_op_threads: must be >= 1, got {self.intra_op_threads}")
        self.class_names = tuple(self.class_names)
        for name in ("class_score_thresholds", "class_mask_thresholds"):
            v = tuple(float(x) for x in getattr(self, name))
            if v and (len(v) != 2 or not all(0.0 < x < 1.0 for x in v)):
                raise ValueError(f"{name}: must be empty or two values in (0, 1) (shepherds_crook, canker), "
                                 f"got {list(v)}")
            setattr(self, name, v)

    def score_threshold_of(self, class_id: int) -> float:
        """The score threshold of map class `class_id` (class_score_thresholds, else score_threshold)."""
        t = self.class_score_thresholds
        return t[class_id] if 0 <= class_id < len(t) else self.score_threshold

    def mask_threshold_of(self, class_id: int) -> float:
        """The mask threshold of map class `class_id` (class_mask_thresholds, else mask_threshold)."""
        t = self.class_mask_thresholds
        return t[class_id] if 0 <= class_id < len(t) else self.mask_threshold


def box_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU matrix (len(a), len(b)) of xyxy boxes."""
    lt = np.maximum(a[:, None, :2], b[None, :, :2])
    rb = np.minimum(a[:, None, 2:], b[None, :, 2:])
    inter = np.prod(np.clip(rb - lt, 0, None), axis=2)
    area_a = np.prod(np.clip(a[:, 2:] - a[:, :2], 0, None), axis=1)
    area_b = np.prod(np.clip(b[:, 2:] - b[:, :2], 0, None), axis=1)
    union = area_a[:, None] + area_b[None, :] - inter
    return np.where(union > 0, inter / np.where(union > 0, union, 1), 0.0)


def nms(boxes: np.ndarray, scores: np.ndarray, iou_threshold: float, classes: np.ndarray | None = None
        ) -> np.ndarray:
    """Greedy non-maximum suppression: indices kept, by descending score. With `classes`, boxes only
    suppress boxes of their own class (per-class NMS)."""
    order = np.argsort(-scores, kind="stable")
    boxes, scores = boxes[order], scores[order]
    if classes is not None:
        # offset boxes per class so boxes of different classes never overlap (the Ultralytics trick)
        offset = (classes[order].astype(np.float64) * (float(np.abs(boxes).max(initial=0.0)) + 1.0))[:, None]
        boxes = boxes + offset
    iou = box_iou(boxes, boxes)
    keep = []
    suppressed = np.zeros(len(boxes), bool)
    for i in range(len(boxes)):
        if suppressed[i]:
            continue
        keep.append(i)
        suppressed |= iou[i] >= iou_threshold
    return order[np.array(keep, dtype=np.int64)]


@dataclass
class RawDetections:
    """Decoded rows in letterbox pixels: boxes (n, 4) xyxy, scores (n,), classes (n,) int, coeffs (n, nm)."""

    boxes: np.ndarray
    scores: np.ndarray
    classes: np.ndarray
    coeffs: np.ndarray

    def take(self, idx: np.ndarray) -> RawDetections:
        return RawDetections(self.boxes[idx], self.scores[idx], self.classes[idx], self.coeffs[idx])


def decode_end2end(output0: np.ndarray, nm: int, score_threshold: float) -> RawDetections:
    """Rows of a YOLO26 end-to-end output [1, N, 6 + nm] with score >= threshold, by descending score."""
    rows = np.asarray(output0, dtype=np.float32)[0]
    rows = rows[rows[:, 4] >= score_threshold]
    rows = rows[np.argsort(-rows[:, 4], kind="stable")]
    return RawDetections(rows[:, :4].astype(np.float64), rows[:, 4].astype(np.float64),
                         np.rint(rows[:, 5]).astype(np.int64), rows[:, 6:6 + nm])


def decode_v8(output0: np.ndarray, nm: int, score_threshold: float, nms_iou: float) -> RawDetections:
    """A YOLOv8/11 output [1, 4 + nc + nm, N]: class = argmax of the nc scores, threshold, xywh -> xyxy,
    per-class NMS; by descending score."""
    pred = np.asarray(output0, dtype=np.float32)[0].T  # (N, 4 + nc + nm)
    nc = pred.shape[1] - 4 - nm
    cls_scores = pred[:, 4:4 + nc]
    classes = np.argmax(cls_scores, axis=1)
    scores = cls_scores[np.arange(len(pred)), classes]
    sel = scores >= score_threshold
    pred, classes, scores = pred[sel], classes[sel], scores[sel].astype(np.float64)
    cxcy, wh = pred[:, :2].astype(np.float64), pred[:, 2:4].astype(np.float64)
    boxes = np.concatenate([cxcy - wh / 2, cxcy + wh / 2], axis=1)
    raw = RawDetections(boxes, scores, classes.astype(np.int64), pred[:, 4 + nc:])
    if len(scores) == 0:
        return raw
    return raw.take(nms(boxes, scores, nms_iou, classes))


def masks_in_boxes(coeffs: np.ndarray, protos: np.ndarray, boxes_img: np.ndarray, lb: LetterboxTransform,
                   input_width: int, width: int, height: int, mask_threshold: float | np.ndarray
                   ) -> list[np.ndarray]:
    """Boolean masks cropped to each image box (integer_box of boxes_img, shape (y2-y1, x2-x1)):
    logit = coeffs . protos, sampled bilinearly at each image pixel centre mapped into prototype coordinates
    (image -> letterbox: x*scale + pad; letterbox -> prototype: / stride), logit > logit(mask_threshold)
    (one threshold, or one per box)."""
    nm, ph, pw = protos.shape[-3:]
    stride = input_width / pw
    logits = (coeffs.astype(np.float32) @ protos.reshape(nm, ph * pw).astype(np.float32)).reshape(-1, ph, pw)
    thr = np.broadcast_to(np.asarray(mask_threshold, dtype=np.float64), (len(boxes_img),))
    out = []
    for k, box in enumerate(boxes_img):
        cut = math.log(thr[k] / (1.0 - thr[k]))
        x1, y1, x2, y2 = integer_box(box, width, height)
        if x2 <= x1 or y2 <= y1:
            out.append(np.zeros((max(y2 - y1, 0), max(x2 - x1, 0)), bool))
            continue
        us = ((np.arange(x1, x2) + 0.5) * lb.scale + lb.pad_left) / stride - 0.5
        vs = ((np.arange(y1, y2) + 0.5) * lb.scale + lb.pad_top) / stride - 0.5
        mx, my = np.meshgrid(us.astype(np.float32), vs.astype(np.float32))
        sampled = cv2.remap(logits[k], mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        out.append(sampled > cut)
    return out


def describe_thresholds(o: YoloSegOptions) -> str:
    """The score and mask thresholds in effect, per class when they differ by class."""
    if not (o.class_score_thresholds or o.class_mask_thresholds):
        return f"score >= {o.score_threshold:g}, mask > {o.mask_threshold:g}"
    return ", ".join(f"{DEFAULT_CLASS_NAMES.get(c, c)} score >= {o.score_threshold_of(c):g} mask > "
                     f"{o.mask_threshold_of(c):g}" for c in (0, 1))


def _with_model_thresholds(options: YoloSegOptions, metadata: dict[str, str], where: str) -> YoloSegOptions:
    """`options` with the per-class thresholds of the model's metadata filled in where the configuration left
    them empty (YoloSegOptions). A malformed metadata entry is a ModelContractError naming the model."""
    import dataclasses
    import json

    changes = {}
    for key in ("class_score_thresholds", "class_mask_thresholds"):
        if getattr(options, key) or key not in metadata:
            continue
        try:
            changes[key] = tuple(float(x) for x in json.loads(metadata[key]))
            dataclasses.replace(options, **{key: changes[key]})
        except (ValueError, TypeError) as exc:
            raise ModelContractError(f"{where}: metadata {key} = {metadata[key]!r}: {exc}") from None
    return dataclasses.replace(options, **changes) if changes else options


def tile_grid(width: int, height: int, n: int, overlap: float) -> list[tuple[int, int, int, int]]:
    """n x n crops (x0, y0, x1, y1) of a width x height image, each (1 + overlap) / n of it per side (integer
    px), evenly spaced from one border to the other, so together they cover it."""
    tw, th = min(width, math.ceil(width * (1.0 + overlap) / n)), min(height, math.ceil(height * (1.0 + overlap) / n))
    xs = np.linspace(0, width - tw, n).round().astype(int) if n > 1 else np.zeros(1, int)
    ys = np.linspace(0, height - th, n).round().astype(int) if n > 1 else np.zeros(1, int)
    return [(int(x), int(y), int(x) + tw, int(y) + th) for y in ys for x in xs]


class DetectorInferenceError(PerceptionError):
    """The detector model failed while running on a capture (ONNX Runtime error or outputs that break the
    contract checked at load)."""


def _dim(d) -> int | None:
    """An ONNX Runtime dimension: the int, or None for a symbolic (dynamic) one."""
    return d if isinstance(d, int) and d >= 0 else None


class YoloSegDetector:
    """`Detector` running an Ultralytics YOLO-seg ONNX export (YOLO26 end-to-end or YOLOv8/11).

    Loading checks the whole contract before anything moves: one float input [1, 3, H, W], a detection
    output and a prototype output of the ranks and static sizes of `EXPECTED_IO`, the classes (model_classes.py:
    by name from the metadata or from `class_names`), and one test inference on a blank image whose output
    shapes must match. Errors are ModelContractError naming the model. Detections carry the map's class ids
    (0 crook, 1 canker), whatever the model's own class order."""

    simulated = False

    def __init__(self, options: YoloSegOptions):
        self.options = options
        self.needs_full_resolution = options.full_resolution
        self._where = where = f"YoloSegDetector: model {options.model_path!r}"
        self._session = open_onnx_session(options.model_path, options.intra_op_threads, "YoloSegDetector")
        inputs, outputs = self._session.get_inputs(), self._session.get_outputs()
        got = f"got inputs {describe_io(inputs)}; outputs {describe_io(outputs)}"
        if len(inputs) != 1 or len(inputs[0].shape) != 4 or inputs[0].type != "tensor(float)" \
                or _dim(inputs[0].shape[1]) not in (None, 3) or _dim(inputs[0].shape[0]) not in (None, 1):
            raise ModelContractError(f"{where}: {EXPECTED_IO}; {got}")
        by_name = {o.name: o for o in outputs}
        if "output0" in by_name and "output1" in by_name:
            det_out, proto_out = by_name["output0"], by_name["output1"]
        else:
            rank3 = [o for o in outputs if len(o.shape) == 3]
            rank4 = [o for o in outputs if len(o.shape) == 4]
            if len(rank3) != 1 or len(rank4) != 1:
                raise ModelContractError(f"{where}: {EXPECTED_IO}; {got}")
            det_out, proto_out = rank3[0], rank4[0]
        if len(det_out.shape) != 3 or len(proto_out.shape) != 4 \
                or "float" not in det_out.type or "float" not in proto_out.type:
            raise ModelContractError(f"{where}: {EXPECTED_IO}; {got}")
        self._input_name = inputs[0].name
        self._output_names = [det_out.name, proto_out.name]
        ih, iw = _dim(inputs[0].shape[2]), _dim(inputs[0].shape[3])
        self.input_height = ih if ih else options.input_height
        self.input_width = iw if iw else options.input_width
        self.metadata = dict(self._session.get_modelmeta().custom_metadata_map)
        self.class_map = resolve_class_map(self.metadata, options.class_names, where)
        self.options = options = _with_model_thresholds(options, self.metadata, where)
        self.layout = options.layout
        if self.layout == "auto" and "end2end" in self.metadata:
            self.layout = "end2end" if self.metadata["end2end"].strip().lower() == "true" else "v8"
        # static shapes: everything known before the first inference is checked now
        self._check_shapes([_dim(d) for d in det_out.shape], [_dim(d) for d in proto_out.shape], got)
        # one inference on a blank letterbox: dynamic shapes, unsupported operators and runtime failures of a
        # wrong model show here, at start-up, not at the first viewpoint after the arm has moved
        try:
            blank = np.full((1, 3, self.input_height, self.input_width), options.pad_value / 255.0, np.float32)
            out0, protos = self._session.run(self._output_names, {self._input_name: blank})
        except Exception as exc:  # noqa: BLE001 - ORT raises several types; all mean: this model cannot run
            raise ModelContractError(f"{where}: the test inference at load failed: {' '.join(str(exc).split())}") \
                from exc
        self._check_shapes(list(np.shape(out0)), list(np.shape(protos)), "the test inference returned "
                           f"output0 {list(np.shape(out0))}, output1 {list(np.shape(protos))}")
        self._unknown_warned = False
        self.description = (f"model {options.model_path} (YOLO-seg {self.layout}, ONNX Runtime, "
                            f"{self.input_width} x {self.input_height} input; classes {describe_class_map(self.class_map)}; "
                            f"{describe_thresholds(options)})")

    def _check_shapes(self, det: list, proto: list, got: str) -> None:
        """Check output shapes (None = not known yet) against the contract; resolve layout "auto" once the
        detection output's width is known. Raises ModelContractError naming the model."""
        where = self._where
        if proto[0] not in (None, 1) or det[0] not in (None, 1):
            raise ModelContractError(f"{where}: outputs must have batch 1; {got}")
        nm = proto[1]
        if nm is None:
            raise ModelContractError(f"{where}: output1 (prototypes) needs a fixed mask count; {got}")
        ph, pw = proto[2], proto[3]
        if ph is not None and pw is not None:
            if ph < 1 or pw < 1 or self.input_height % ph or self.input_width % pw \
                    or self.input_height // ph != self.input_width // pw:
                raise ModelContractError(f"{where}: prototypes {ph} x {pw} are not the input "
                                         f"{self.input_height} x {self.input_width} over one integer stride; {got}")
        if self.layout == "auto" and det[2] is not None:
            self.layout = "end2end" if det[2] == 6 + nm else "v8"
        if self.layout == "end2end" and det[2] is not None and det[2] != 6 + nm:
            raise ModelContractError(f"{where}: end-to-end output0 must be [1, N, {6 + nm}] for {nm} prototypes; "
                                     f"{got}")
        if self.layout == "v8" and det[1] is not None:
            nc = det[1] - 4 - nm
            if nc != len(self.class_map):
                raise ModelContractError(f"{where}: YOLOv8/11 output0 must be [1, 4 + nc + {nm}, N] with nc = "
                                         f"{len(self.class_map)} classes (the model's names), so "
                                         f"{4 + len(self.class_map) + nm} rows; {got}")

    def name_of(self, class_id: int) -> str:
        return DEFAULT_CLASS_NAMES.get(int(class_id), f"class_{int(class_id)}")

    def detect(self, image_rgb: np.ndarray, context: DetectionContext | None = None) -> list[Detection]:
        """Instances in an RGB uint8 image, in its pixel coordinates, by descending score; class ids are the
        map's (0 crook, 1 canker). Raises DetectorInferenceError when the model fails on this image. With
        options.tiles > 1 the whole image's and every tile's detections, per-class NMS over them."""
        o = self.options
        dets = self._detect_one(image_rgb)
        if o.tiles <= 1:
            return dets
        h, w = image_rgb.shape[:2]
        for x0, y0, x1, y1 in tile_grid(w, h, o.tiles, o.tile_overlap):
            for d in self._detect_one(np.ascontiguousarray(image_rgb[y0:y1, x0:x1])):
                d.box_xyxy = np.asarray(d.box_xyxy, dtype=np.float64) + np.array([x0, y0, x0, y0], np.float64)
                dets.append(d)
        boxes = np.array([d.box_xyxy for d in dets], dtype=np.float64).reshape(-1, 4)
        keep = nms(boxes, np.array([d.score for d in dets]), o.nms_iou, np.array([d.class_id for d in dets]))
        return [dets[i] for i in keep[:o.max_detections]]

    def _detect_one(self, image_rgb: np.ndarray) -> list[Detection]:
        """`detect` of one image through one letterboxed inference."""
        o = self.options
        h, w = image_rgb.shape[:2]
        lb_img, lb = letterbox(image_rgb, self.input_width, self.input_height, o.pad_value)
        blob = np.ascontiguousarray(lb_img.transpose(2, 0, 1)[None], dtype=np.float32) * np.float32(1 / 255.0)
        try:
            out0, protos = self._session.run(self._output_names, {self._input_name: blob})
            self._check_shapes(list(out0.shape), list(protos.shape), f"got output0 {list(out0.shape)}, "
                               f"output1 {list(protos.shape)}")
        except Exception as exc:  # noqa: BLE001 - any failure of the model on this image
            first = " ".join(str(exc).split())   # ORT messages span lines; run.json wants one
            raise DetectorInferenceError(f"{self._where}: inference failed: {first}") from exc
        nm = protos.shape[1]
        floor = min([o.score_threshold, *o.class_score_thresholds])   # per-class cuts applied after mapping
        if self.layout == "end2end":
            raw = decode_end2end(out0, nm, floor)
        else:
            raw = decode_v8(out0, nm, floor, o.nms_iou)
        # model index -> map class; -1 = ignored (class_names "ignore") or outside the model's names
        mapped = np.array([-1 if self.class_map.get(int(c)) is None else self.class_map[int(c)]
                           for c in raw.classes], dtype=np.int64)
        if (~np.isin(raw.classes, list(self.class_map))).any() and not self._unknown_warned:
            log.warning("%s: class ids %s outside the model's names are dropped", self._where,
                        sorted(set(raw.classes.tolist()) - set(self.class_map)))
            self._unknown_warned = True
        keep = mapped >= 0
        if o.class_score_thresholds:
            keep &= raw.scores >= np.array([o.score_threshold_of(int(c)) for c in mapped])
        raw = raw.take(np.flatnonzero(keep))
        raw.classes = mapped[keep]
        if o.merge_duplicates and len(raw.scores) > 1:
            raw = raw.take(nms(raw.boxes, raw.scores, o.duplicate_iou))
        raw = raw.take(np.arange(min(len(raw.scores), o.max_detections)))
        boxes = lb.to_image(raw.boxes)
        boxes = np.clip(boxes, 0.0, np.array([w, h, w, h], dtype=np.float64))
        mask_thr = np.array([o.mask_threshold_of(int(c)) for c in raw.classes]) if o.class_mask_thresholds \
            else o.mask_threshold
        masks = masks_in_boxes(raw.coeffs, protos[0], boxes, lb, self.input_width, w, h, mask_thr)
        return [Detection(int(c), self.name_of(c), float(s), b, m)
                for c, s, b, m in zip(raw.classes, raw.scores, boxes, masks) if m.size > 0]
