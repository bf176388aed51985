"""Rasterization of instance masks into class/confidence maps: background init, ascending score order."""
from __future__ import annotations

import numpy as np

from pipeline.perception.detection import Detection
from pipeline.perception.rasterize import rasterize_detections


def det(cls, score, box, mask=None):
    return Detection(cls, f"c{cls}", score, np.array(box, float), mask)


def test_background_initialisation():
    cls, conf, inst = rasterize_detections([], 8, 6)
    assert np.all(cls == -1) and np.all(conf == np.float32(0.3)) and np.all(inst == -1)
    cls, conf, _ = rasterize_detections([], 8, 6, background_class=-1, background_confidence=0.5)
    assert np.all(conf == np.float32(0.5))


def test_higher_score_wins_regardless_of_list_order():
    low = det(1, 0.4, [0, 0, 6, 4])
    high = det(0, 0.8, [3, 2, 8, 6])
    for dets in ([low, high], [high, low]):
        cls, conf, inst = rasterize_detections(dets, 10, 8)
        assert cls[3, 4] == 0 and conf[3, 4] == np.float32(0.8)   # overlap: the 0.8 instance
        assert cls[0, 0] == 1 and conf[0, 0] == np.float32(0.4)
        assert cls[7, 9] == -1 and conf[7, 9] == np.float32(0.3)
        assert dets[inst[3, 4]] is high


def test_mask_lookup_float_box_and_clamping():
    # box [1.2, 0.5, 4.1, 3.0] -> integer [1, 5) x [0, 3); mask 3 x 4 covers it exactly
    mask = np.array([[1, 0, 0, 1], [0, 1, 1, 0], [0, 0, 0, 0]], bool)
    cls, _, _ = rasterize_detections([det(0, 0.9, [1.2, 0.5, 4.1, 3.0], mask)], 6, 4)
    expected = np.full((4, 6), -1)
    expected[0:3, 1:5][mask] = 0
    np.testing.assert_array_equal(cls, expected)
    # a half-resolution mask is looked up nearest: each mask pixel covers 2 x 2 image pixels
    small = np.array([[1, 0], [0, 1]], bool)
    cls, _, _ = rasterize_detections([det(1, 0.9, [0, 0, 4, 4], small)], 4, 4)
    np.testing.assert_array_equal(cls == 1, np.kron(small, np.ones((2, 2), bool)))
    # boxes past the border are clamped; empty boxes are ignored
    cls, _, _ = rasterize_detections([det(0, 0.5, [-3, -3, 2, 2]), det(1, 0.6, [9, 9, 12, 12])], 4, 4)
    assert (cls == 0).sum() == 4 and not (cls == 1).any()


def test_masked_out_pixels_keep_lower_instance():
    full = det(1, 0.4, [0, 0, 4, 4])
    holed = det(0, 0.9, [0, 0, 4, 4], np.eye(4, dtype=bool))
    cls, conf, _ = rasterize_detections([holed, full], 4, 4)
    np.testing.assert_array_equal(cls, np.where(np.eye(4, dtype=bool), 0, 1))
