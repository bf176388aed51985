"""The SIMULATED oracle detector and its noise model."""
from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.perception.detection import DetectionContext
from pipeline.perception.errors import PerceptionError
from pipeline.perception.oracle import OracleDetector, OracleOptions

W, H = 160, 120


def context(depth_value: float, patch: tuple[slice, slice], cls: int = 0, bark_class: int = 7):
    ids = np.full((H, W), -1, np.int32)
    ids[patch] = 4
    ids[100:, :] = 9  # a branch (non-symptom instance)
    depth = np.full((H, W), depth_value, np.float32)
    depth[:10] = np.nan
    return DetectionContext(depth_m=depth, instance_ids=ids, instance_classes={4: cls, 9: bark_class},
                            fx=150.0, fy=150.0, cx=(W - 1) / 2, cy=(H - 1) / 2, full_width=W * 3)


def rate_and_mean_conf(ctx, trials=300, **kw):
    det = OracleDetector(OracleOptions(seed=3, fp_rate_per_image=0.0, **kw))
    hits = [d for _ in range(trials) for d in det.detect(np.zeros((H, W, 3), np.uint8), ctx)]
    return len(hits) / trials, (np.mean([d.score for d in hits]) if hits else 0.0), hits


def test_close_views_are_confident_and_far_single_views_uncertain():
    close = context(0.4, (slice(50, 80), slice(70, 100)))   # 900 px -> 8100 full-res px, centred
    far = context(0.95, (slice(55, 62), slice(76, 83)))     # 49 px, at 0.95 m
    p_close, c_close, hits = rate_and_mean_conf(close)
    p_far, c_far, _ = rate_and_mean_conf(far)
    assert p_close > 0.85 and c_close > 0.8
    assert p_far < 0.4 and c_far < 0.5
    assert all(d.simulated and d.instance_id == 4 for d in hits)


def test_quality_factors():
    o = OracleDetector()
    q0 = o.quality(2000, 0.4, 0.0)
    assert o.quality(200, 0.4, 0.0) < q0
    assert o.quality(2000, 0.9, 0.0) < q0
    assert o.quality(2000, 0.4, math.radians(20)) < q0
    assert 0.0 <= o.quality(1e9, 0.0, 0.0) <= 1.0


def test_masks_are_the_visible_pixels_and_detections_are_flagged_simulated():
    ctx = context(0.4, (slice(50, 80), slice(70, 100)), cls=1)
    det = OracleDetector(OracleOptions(p_detect_max=1.0, detect_quality_exponent=1e-9, confusion_max=0.0,
                                       fp_rate_per_image=0.0))
    (d,) = det.detect(np.zeros((H, W, 3), np.uint8), ctx)
    assert d.simulated and d.class_id == 1 and d.class_name == "canker"
    np.testing.assert_array_equal(d.box_xyxy, [70, 50, 100, 80])
    assert d.mask.shape == (30, 30) and d.mask.all()
    obs = det.last_observations[0]
    assert obs.visible_px_full == 900 * 9 and obs.distance_m == pytest.approx(0.4)
    assert 0.3 <= d.score <= 0.95


def test_false_positives_land_on_bark_with_low_confidence():
    ctx = context(0.5, (slice(50, 80), slice(70, 100)))
    det = OracleDetector(OracleOptions(seed=1, fp_rate_per_image=3.0, p_detect_max=0.0))
    fps = [d for _ in range(30) for d in det.detect(np.zeros((H, W, 3), np.uint8), ctx)]
    assert len(fps) > 30
    for d in fps:
        assert d.simulated and d.instance_id is None and 0.3 <= d.score <= 0.45
        x1, y1, x2, y2 = d.box_xyxy.astype(int)
        ids = ctx.instance_ids[y1:y2, x1:x2]
        depth = ctx.depth_m[y1:y2, x1:x2]
        assert not np.any(ids[d.mask] == 4)          # never on the symptom
        assert np.all(np.isfinite(depth[d.mask]))    # only where stereo saw a surface


def test_seeded_and_refuses_real_captures():
    ctx = context(0.6, (slice(50, 70), slice(70, 90)))
    a = [(d.class_id, d.score) for d in OracleDetector(OracleOptions(seed=5)).detect(None, ctx)]
    b = [(d.class_id, d.score) for d in OracleDetector(OracleOptions(seed=5)).detect(None, ctx)]
    assert a == b
    with pytest.raises(PerceptionError, match="simulated"):
        OracleDetector().detect(np.zeros((H, W, 3), np.uint8), DetectionContext())
    with pytest.raises(ValueError, match="conf_min, conf_max"):
        OracleOptions(conf_min=0.9, conf_max=0.5)
