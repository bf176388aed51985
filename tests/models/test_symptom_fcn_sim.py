"""The shipped detector network (models/symptom_fcn_sim.onnx, trained on SIMULATED renders; MODEL_CARD.md):
it passes the runner's load-time contract, and on views of a held-out tree it segments the cankers it was
measured to find (the card's held-out numbers come from training/evaluate.py on the whole val split)."""
from __future__ import annotations


import cv2
import numpy as np
import pytest

from mocks.sim.dataset import DatasetOptions, write_dataset
from models import SIM_SYMPTOM_DETECTOR, SIM_SYMPTOM_DETECTOR_V2
from pipeline.perception.detection import integer_box
from pipeline.perception.yolo_seg import YoloSegDetector, YoloSegOptions

MODEL = SIM_SYMPTOM_DETECTOR
HELD_OUT_TREE = 1016     # a val tree of the card's dataset (seed 1000, 16 train trees): never trained on


def test_the_shipped_model_meets_the_runner_contract():
    det = YoloSegDetector(YoloSegOptions(model_path=str(MODEL)))
    assert det.layout == "v8" and det.class_map == {0: 0, 1: 1}
    assert (det.input_width, det.input_height) == (448, 352)
    assert MODEL.stat().st_size < 5e6


def test_v2_meets_the_contract_and_carries_its_own_thresholds():
    # a configuration's single score/mask thresholds (the simulated 0.15 / 0.3) give way to the model's per-class ones
    det = YoloSegDetector(YoloSegOptions(model_path=str(SIM_SYMPTOM_DETECTOR_V2), score_threshold=0.15,
                                         mask_threshold=0.3))
    assert det.layout == "v8" and det.class_map == {0: 0, 1: 1}
    assert (det.input_width, det.input_height) == (448, 352)
    assert SIM_SYMPTOM_DETECTOR_V2.stat().st_size < 5e6
    assert [det.options.score_threshold_of(c) for c in (0, 1)] == [0.4, 0.4]
    assert [det.options.mask_threshold_of(c) for c in (0, 1)] == [0.85, 0.85]


@pytest.mark.slow
def test_it_segments_cankers_of_a_held_out_tree(tmp_path):
    # views 0-9 of the held-out tree, rendered exactly as in the card's val split
    write_dataset(DatasetOptions(train_trees=0, val_trees=1, views_per_tree=10, seed=HELD_OUT_TREE), tmp_path)
    det = YoloSegDetector(YoloSegOptions(model_path=str(MODEL), full_resolution=False))
    tp = fp = fn = 0
    for img_path in sorted((tmp_path / "images" / "val").glob("*.png")):
        img = cv2.imread(str(img_path))[:, :, ::-1].copy()
        ids = cv2.imread(str(tmp_path / "masks" / "val" / img_path.name), cv2.IMREAD_UNCHANGED).astype(int) - 1
        h, w = ids.shape
        label = (tmp_path / "labels" / "val" / f"{img_path.stem}.txt").read_text().splitlines()
        truth = np.zeros((h, w), np.uint8)
        for line in label:
            if line.startswith("1 "):
                xy = np.array(line.split()[1:], float).reshape(-1, 2) * [w, h] - 0.5
                cv2.fillPoly(truth, [np.rint(xy).astype(np.int32)], 1)
        pred = np.zeros((h, w), bool)
        for d in det.detect(img):
            if d.class_id == 1:
                x1, y1, x2, y2 = integer_box(d.box_xyxy, w, h)
                pred[y1:y2, x1:x2] |= d.mask
        truth = truth.astype(bool)
        tp, fp, fn = tp + int((pred & truth).sum()), fp + int((pred & ~truth).sum()), fn + int((~pred & truth).sum())
    assert tp + fn > 1000, "the views should show cankers"
    iou = tp / (tp + fp + fn)
    assert iou > 0.4, (tp, fp, fn)
