"""YOLO-seg decoding of both export layouts against small ONNX graphs whose outputs are known.

Geometry used throughout: image 320 x 240, model input 256 x 256, prototypes 32 x 64 x 64 (stride 4).
Letterbox: scale r = 0.8, no horizontal padding, 32 rows of padding on top (and bottom), so an image point
(x, y) is at letterbox (0.8 x, 0.8 y + 32), and a prototype cell edge i is at image x = 5 i, y = 5 j - 40.
"""
from __future__ import annotations

import numpy as np
import pytest

from pipeline.perception.errors import ModelContractError, ModelFileError
from pipeline.perception.letterbox import letterbox
from pipeline.perception.yolo_seg import YoloSegDetector, YoloSegOptions, nms, tile_grid

from .onnx_graphs import constant_yolo_graph

IMG_W, IMG_H = 320, 240
IN = 256
NM = 32
NAMES = "{0: 'shepherds_crook', 1: 'canker'}"

BOX_A = np.array([50.0, 40.0, 150.0, 120.0])    # image px; class 0 (and its duplicate, class 1)
BOX_B = np.array([260.0, 180.0, 330.0, 250.0])  # crosses the right and bottom image borders; class 1


def to_lb(box):
    return np.array([box[0] * 0.8, box[1] * 0.8 + 32, box[2] * 0.8, box[3] * 0.8 + 32])


def prototypes() -> np.ndarray:
    """Channel 0: +10 on cells x 12..27, y 18..29 (image [60, 140) x [50, 110)), -10 elsewhere.
    Channel 2: +10 on cells x >= 50, y >= 45 (image x >= 250, y >= 185, into the bottom padding)."""
    p = np.full((1, NM, 64, 64), -10.0, np.float32)
    p[0, 0, 18:30, 12:28] = 10.0
    p[0, 2, 45:, 50:] = 10.0
    p[0, 3:] = 0.0
    return p


def coeffs(channel: int) -> np.ndarray:
    c = np.zeros(NM, np.float32)
    c[channel] = 1.0
    return c


def expected_mask_a() -> np.ndarray:
    m = np.zeros((80, 100), bool)  # box A: rows 40..120, cols 50..150
    m[50 - 40:110 - 40, 60 - 50:140 - 50] = True
    return m


def assert_mask_a(mask: np.ndarray) -> None:
    """The rectangle of channel 0 inside box A; bilinear upsampling of the prototypes rounds its corners, so
    only pixels within 2 px of a corner may differ, and only by being off."""
    expected = expected_mask_a()
    assert mask.shape == expected.shape
    rows, cols = np.nonzero(mask != expected)
    assert len(rows) <= 16 and not mask[rows, cols].any()
    corners = np.array([(10, 10), (10, 89), (69, 10), (69, 89)])
    for r, c in zip(rows, cols):
        assert np.abs(corners - (r, c)).max(axis=1).min() <= 2, (r, c)


def expected_mask_b() -> np.ndarray:
    m = np.zeros((60, 60), bool)  # box B clipped to [260, 320) x [180, 240)
    m[185 - 180:, :] = True
    return m


def image() -> np.ndarray:
    return np.random.default_rng(1).integers(0, 255, (IMG_H, IMG_W, 3), dtype=np.uint8)


@pytest.fixture
def e2e_model(tmp_path):
    rows = np.zeros((1, 300, 6 + NM), np.float32)
    rows[0, 0, :6] = [*to_lb(BOX_A), 0.9, 0]
    rows[0, 0, 6:] = coeffs(0)
    rows[0, 1, :6] = [*to_lb(BOX_A), 0.6, 1]           # same box, other class (top-k over anchor x class)
    rows[0, 1, 6:] = coeffs(0)
    rows[0, 2, :6] = [*to_lb(BOX_B), 0.5, 1]
    rows[0, 2, 6:] = coeffs(2)
    rows[0, 3, :6] = [10, 40, 60, 90, 0.29, 0]          # below the 0.3 threshold
    meta = {"task": "segment", "names": NAMES, "end2end": "True", "stride": "32", "imgsz": "[256, 256]"}
    return constant_yolo_graph(tmp_path / "yolo26.onnx", rows, prototypes(), (IN, IN), meta)


@pytest.fixture
def v8_model(tmp_path):
    n = 64
    out = np.zeros((1, 4 + 2 + NM, n), np.float32)

    def put(k, box_img, scores, ch):
        b = to_lb(box_img)
        out[0, :4, k] = [(b[0] + b[2]) / 2, (b[1] + b[3]) / 2, b[2] - b[0], b[3] - b[1]]
        out[0, 4:6, k] = scores
        out[0, 6:, k] = coeffs(ch)

    put(0, BOX_A, [0.9, 0.1], 0)
    put(1, BOX_A + [2, 1, 2, 1], [0.8, 0.05], 0)       # near-duplicate, same class: NMS removes it
    put(2, BOX_A, [0.2, 0.6], 0)                       # same box, argmax class 1
    put(3, BOX_B, [0.1, 0.5], 2)
    put(4, np.array([10.0, 40, 60, 90]), [0.25, 0.2], 0)  # below threshold
    return constant_yolo_graph(tmp_path / "yolov8.onnx", out, prototypes(), (IN, IN), {"names": NAMES})


def check_a_and_b(dets):
    a, b = dets[0], dets[-1]
    assert (a.class_id, a.class_name) == (0, "shepherds_crook") and a.score == pytest.approx(0.9)
    np.testing.assert_allclose(a.box_xyxy, BOX_A, atol=1e-4)
    assert_mask_a(a.mask)
    assert (b.class_id, b.class_name) == (1, "canker") and b.score == pytest.approx(0.5)
    np.testing.assert_allclose(b.box_xyxy, [260, 180, 320, 240], atol=1e-4)  # clipped to the image
    assert b.mask.shape == (60, 60)
    np.testing.assert_array_equal(b.mask, expected_mask_b())


@pytest.mark.parametrize("layout", ["auto", "end2end"])
def test_end2end_layout_decodes_known_outputs(e2e_model, layout):
    det = YoloSegDetector(YoloSegOptions(model_path=str(e2e_model), layout=layout))
    assert det.layout == "end2end" and (det.input_width, det.input_height) == (IN, IN)
    dets = det.detect(image())
    assert len(dets) == 2  # duplicate with the other class merged, 0.29 dropped
    check_a_and_b(dets)


def test_end2end_duplicate_box_with_two_classes_kept_when_not_merging(e2e_model):
    det = YoloSegDetector(YoloSegOptions(model_path=str(e2e_model), merge_duplicates=False))
    dets = det.detect(image())
    assert [(d.class_id, round(d.score, 3)) for d in dets] == [(0, 0.9), (1, 0.6), (1, 0.5)]
    np.testing.assert_allclose(dets[1].box_xyxy, BOX_A, atol=1e-4)
    assert_mask_a(dets[1].mask)


def test_v8_layout_with_nms(v8_model):
    det = YoloSegDetector(YoloSegOptions(model_path=str(v8_model)))
    dets = det.detect(image())
    assert len(dets) == 2
    check_a_and_b(dets)
    # class-aware NMS alone keeps the same box reported with the other class
    det = YoloSegDetector(YoloSegOptions(model_path=str(v8_model), merge_duplicates=False, layout="v8"))
    dets = det.detect(image())
    assert [(d.class_id, round(d.score, 3)) for d in dets] == [(0, 0.9), (1, 0.6), (1, 0.5)]


def test_threshold_and_an_explicit_class_mapping_from_config(v8_model):
    # the configuration says model class 0 is canker and 1 is the crook (overriding the metadata)
    det = YoloSegDetector(YoloSegOptions(model_path=str(v8_model), score_threshold=0.2,
                                         class_names=("canker", "Shepherd's crook")))
    dets = det.detect(image())
    assert [(d.class_id, d.class_name) for d in dets] == [(1, "canker"), (0, "shepherds_crook"), (1, "canker")]
    assert dets[-1].score == pytest.approx(0.25)
    assert "0->canker, 1->shepherds_crook" in det.description and str(v8_model) in det.description


def test_per_class_score_and_mask_thresholds(e2e_model):
    # crook cut at 0.25 (keeps the 0.29 row the single 0.3 drops), canker at 0.55 (drops box B's 0.5)
    det = YoloSegDetector(YoloSegOptions(model_path=str(e2e_model), merge_duplicates=False,
                                         class_score_thresholds=(0.25, 0.55)))
    assert [(d.class_id, round(d.score, 3)) for d in det.detect(image())] == [(0, 0.9), (1, 0.6), (0, 0.29)]
    # a crook mask threshold above sigmoid(10) empties the crook masks only; the canker mask is unchanged
    det = YoloSegDetector(YoloSegOptions(model_path=str(e2e_model), class_mask_thresholds=(0.99999, 0.5)))
    a, b = det.detect(image())
    assert a.class_id == 0 and not a.mask.any()
    np.testing.assert_array_equal(b.mask, expected_mask_b())


def e2e_with_meta(tmp_path, **meta):
    """The e2e fixture's rows with extra metadata entries."""
    rows = np.zeros((1, 300, 6 + NM), np.float32)
    for k, (box, score, cls, ch) in enumerate([(BOX_A, 0.9, 0, 0), (BOX_B, 0.5, 1, 2),
                                                 (np.array([10.0, 40, 60, 90]), 0.29, 0, 0)]):
        rows[0, k, :6] = [*to_lb(box), score, cls]
        rows[0, k, 6:] = coeffs(ch)
    base = {"task": "segment", "names": NAMES, "end2end": "True"}
    return constant_yolo_graph(tmp_path / "meta.onnx", rows, prototypes(), (IN, IN), {**base, **meta})


def test_the_models_own_calibrated_thresholds_apply_unless_configured(tmp_path):
    model = e2e_with_meta(tmp_path, class_score_thresholds="[0.25, 0.55]", class_mask_thresholds="[0.5, 0.5]")
    det = YoloSegDetector(YoloSegOptions(model_path=str(model)))
    assert [(d.class_id, round(d.score, 3)) for d in det.detect(image())] == [(0, 0.9), (0, 0.29)]
    assert "shepherds_crook score >= 0.25" in det.description and "canker score >= 0.55" in det.description
    det = YoloSegDetector(YoloSegOptions(model_path=str(model), class_score_thresholds=(0.3, 0.3)))
    assert [(d.class_id, round(d.score, 3)) for d in det.detect(image())] == [(0, 0.9), (1, 0.5)]


def test_malformed_threshold_metadata_is_one_clear_error_at_load(tmp_path):
    model = e2e_with_meta(tmp_path, class_score_thresholds="[0.25]")
    with pytest.raises(ModelContractError, match="metadata class_score_thresholds = '\\[0.25\\]'.*two values"):
        YoloSegDetector(YoloSegOptions(model_path=str(model)))


@pytest.mark.parametrize("value", [(0.2,), (0.2, 1.0), (0.0, 0.3)])
def test_per_class_thresholds_must_be_two_probabilities(value):
    with pytest.raises(ValueError, match="class_score_thresholds: must be empty or two values in"):
        YoloSegOptions(class_score_thresholds=value)


def test_tile_grid_covers_the_image_with_overlap():
    tiles = tile_grid(720, 540, 2, 0.15)
    assert tiles == [(0, 0, 414, 311), (306, 0, 720, 311), (0, 229, 414, 540), (306, 229, 720, 540)]
    cover = np.zeros((540, 720), bool)
    for x0, y0, x1, y1 in tiles:
        cover[y0:y1, x0:x1] = True
    assert cover.all() and tile_grid(720, 540, 1, 0.15) == [(0, 0, 720, 540)]


def test_tiled_inference_adds_each_tiles_detections_in_image_coordinates(e2e_model):
    img = image()
    whole = YoloSegDetector(YoloSegOptions(model_path=str(e2e_model)))
    tiled = YoloSegDetector(YoloSegOptions(model_path=str(e2e_model), tiles=2))
    got = tiled.detect(img)
    x0, y0, x1, y1 = tile_grid(IMG_W, IMG_H, 2, 0.15)[3]
    crop = whole.detect(np.ascontiguousarray(img[y0:y1, x0:x1]))    # the bottom-right tile alone
    assert len(got) > len(whole.detect(img))
    for d in crop:
        shifted = np.asarray(d.box_xyxy) + [x0, y0, x0, y0]
        assert any(g.class_id == d.class_id and np.allclose(g.box_xyxy, shifted, atol=1e-6)
                   and g.mask.shape == d.mask.shape and (g.mask == d.mask).all() for g in got)
    assert all(0 <= g.box_xyxy[0] <= g.box_xyxy[2] <= IMG_W and 0 <= g.box_xyxy[1] <= g.box_xyxy[3] <= IMG_H
               for g in got)


def test_letterbox_geometry():
    img = image()
    out, lb = letterbox(img, IN, IN)
    assert out.shape == (IN, IN, 3) and (lb.scale, lb.pad_left, lb.pad_top) == (0.8, 0, 32)
    assert np.all(out[:32] == 114) and np.all(out[-32:] == 114)
    np.testing.assert_allclose(lb.to_image(lb.to_letterbox(BOX_A)), BOX_A)


def test_nms_per_class():
    boxes = np.array([[0, 0, 10, 10], [1, 0, 11, 10], [0, 0, 10, 10], [50, 50, 60, 60]], float)
    scores = np.array([0.9, 0.8, 0.7, 0.6])
    assert list(nms(boxes, scores, 0.5)) == [0, 3]
    assert list(nms(boxes, scores, 0.5, classes=np.array([0, 0, 1, 0]))) == [0, 2, 3]


def test_missing_model_file_is_one_clear_error(tmp_path):
    path = tmp_path / "nope.onnx"
    with pytest.raises(ModelFileError, match="nope.onnx.*does not exist"):
        YoloSegDetector(YoloSegOptions(model_path=str(path)))
    with pytest.raises(ModelFileError, match="no model file configured"):
        YoloSegDetector(YoloSegOptions())


def test_unexpected_outputs_name_what_was_expected(tmp_path):
    bad = constant_yolo_graph(tmp_path / "bad.onnx", np.zeros((1, 300, 38), np.float32),
                              np.zeros((1, 300, 38), np.float32), (IN, IN), output_names=("boxes", "scores"))
    with pytest.raises(ModelContractError, match=r"output0.*output1.*got inputs images\[1, 3, 256, 256\]"):
        YoloSegDetector(YoloSegOptions(model_path=str(bad)))


def test_end2end_width_mismatch_is_refused_at_load(tmp_path):
    rows = np.zeros((1, 300, 40), np.float32)  # 6 + 34 columns but 32 prototypes
    m = constant_yolo_graph(tmp_path / "m.onnx", rows, prototypes(), (IN, IN), {"end2end": "True", "names": NAMES})
    with pytest.raises(ModelContractError, match=r"m.onnx.*\[1, N, 38\] for 32 prototypes"):
        YoloSegDetector(YoloSegOptions(model_path=str(m)))


def test_dynamic_input_size_uses_the_configured_letterbox(tmp_path):
    rows = np.zeros((1, 300, 6 + NM), np.float32)
    rows[0, 0, :6] = [*to_lb(BOX_A), 0.9, 0]
    rows[0, 0, 6:] = coeffs(0)
    m = constant_yolo_graph(tmp_path / "dyn.onnx", rows, prototypes(), ("height", "width"), {"names": NAMES})
    det = YoloSegDetector(YoloSegOptions(model_path=str(m), input_width=IN, input_height=IN))
    assert (det.input_width, det.input_height) == (IN, IN) and det.layout == "end2end"  # from the test inference
    (a,) = det.detect(image())
    np.testing.assert_allclose(a.box_xyxy, BOX_A, atol=1e-4)
    assert_mask_a(a.mask)


# ---- the model contract, checked at load (issue 15) ----------------------------------------------------------

def _e2e_rows(model_class: int) -> np.ndarray:
    rows = np.zeros((1, 300, 6 + NM), np.float32)
    rows[0, 0, :6] = [*to_lb(BOX_A), 0.9, model_class]
    rows[0, 0, 6:] = coeffs(0)
    return rows


def test_classes_are_mapped_by_name_not_by_index(tmp_path):
    m = constant_yolo_graph(tmp_path / "swapped.onnx", _e2e_rows(0), prototypes(), (IN, IN),
                            {"end2end": "True", "names": "{0: 'canker', 1: 'crook'}"})
    det = YoloSegDetector(YoloSegOptions(model_path=str(m)))
    (a,) = det.detect(image())
    assert (a.class_id, a.class_name) == (1, "canker")      # the map's canker id, not the model's index 0
    assert det.class_map == {0: 1, 1: 0}


@pytest.mark.parametrize("names, needle", [
    ("{0: 'crook', 1: 'canker', 2: 'apple'}", r"model classes \{2: 'apple'\} are not symptom classes"),
    ("{0: 'canker'}", r"has no shepherds_crook class"),
    ("{0: 'crook', 1: 'shepherds_crook', 2: 'canker'}", r"model classes \[0, 1\] all name shepherds_crook"),
    ("not a literal [", r"metadata 'names' is not a dict or list literal"),
    (None, r"no class names \(ONNX metadata 'names' is missing\)"),
])
def test_unknown_or_missing_classes_are_one_clear_error_at_load(tmp_path, names, needle):
    meta = {"end2end": "True"} | ({"names": names} if names is not None else {})
    m = constant_yolo_graph(tmp_path / "named.onnx", _e2e_rows(0), prototypes(), (IN, IN), meta)
    with pytest.raises(ModelContractError, match=needle) as err:
        YoloSegDetector(YoloSegOptions(model_path=str(m)))
    msg = str(err.value)
    assert "named.onnx" in msg and "\n" not in msg and "perception.yolo.class_names" in msg


def test_an_explicit_mapping_may_ignore_a_class_and_must_name_symptoms(tmp_path):
    m = constant_yolo_graph(tmp_path / "three.onnx", _e2e_rows(2), prototypes(), (IN, IN),
                            {"end2end": "True", "names": "{0: 'leaf', 1: 'canker', 2: 'crook'}"})
    with pytest.raises(ModelContractError, match="leaf"):
        YoloSegDetector(YoloSegOptions(model_path=str(m)))
    det = YoloSegDetector(YoloSegOptions(model_path=str(m), class_names=("ignore", "canker", "crook")))
    (a,) = det.detect(image())
    assert a.class_id == 0
    det = YoloSegDetector(YoloSegOptions(model_path=str(m), class_names=("crook", "canker", "ignore")))
    assert det.detect(image()) == []                        # model class 2 is ignored
    with pytest.raises(ModelContractError, match=r"class_names\[1\] = 'bark' is not a symptom class"):
        YoloSegDetector(YoloSegOptions(model_path=str(m), class_names=("crook", "bark", "canker")))


def test_v8_class_count_must_match_the_names(tmp_path):
    out = np.zeros((1, 4 + 3 + NM, 64), np.float32)         # 3 class rows, 2 names
    m = constant_yolo_graph(tmp_path / "v8_3.onnx", out, prototypes(), (IN, IN), {"names": NAMES})
    with pytest.raises(ModelContractError, match=r"nc = 2 classes .* so 38 rows"):
        YoloSegDetector(YoloSegOptions(model_path=str(m), layout="v8"))


def test_prototypes_that_are_not_the_input_over_one_stride_are_refused(tmp_path):
    protos = np.zeros((1, NM, 64, 48), np.float32)          # 256 / 64 = 4 but 256 / 48 is not an integer
    m = constant_yolo_graph(tmp_path / "p.onnx", _e2e_rows(0), protos, (IN, IN), {"names": NAMES})
    with pytest.raises(ModelContractError, match=r"prototypes 64 x 48 are not the input 256 x 256"):
        YoloSegDetector(YoloSegOptions(model_path=str(m)))


def test_dynamic_output_shapes_are_checked_by_the_test_inference_at_load(tmp_path):
    from .onnx_graphs import yolo_graph_failing_on_real_images

    rows = np.zeros((1, 300, 40), np.float32)               # declared [1, n, c]: only the inference tells
    m = yolo_graph_failing_on_real_images(tmp_path / "dyn_out.onnx", rows, prototypes(), (IN, IN),
                                          {"end2end": "True", "names": NAMES})
    with pytest.raises(ModelContractError, match=r"\[1, N, 38\] for 32 prototypes.*test inference returned"):
        YoloSegDetector(YoloSegOptions(model_path=str(m)))


def test_a_model_failing_at_inference_raises_one_detector_error(tmp_path):
    from pipeline.perception.yolo_seg import DetectorInferenceError

    from .onnx_graphs import yolo_graph_failing_on_real_images

    m = yolo_graph_failing_on_real_images(tmp_path / "fails.onnx", _e2e_rows(0), prototypes(), (IN, IN),
                                          {"end2end": "True", "names": NAMES})
    det = YoloSegDetector(YoloSegOptions(model_path=str(m)))   # the blank test inference passes
    with pytest.raises(DetectorInferenceError, match=r"fails.onnx.*inference failed"):
        det.detect(image())
