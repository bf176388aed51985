"""Pyramid rectification straight to the processing size: geometry against the rig's calibration and
agreement with calib's full-resolution path."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from calib.stereo_model import load_rig_stereo_model
from pipeline.perception.rectify import Rectifier

POINTS_LEFT = np.array([[0.0, 0.0, 0.5], [-0.12, -0.08, 0.6], [0.1, 0.07, 0.45], [0.15, -0.1, 0.8]])


def blob_image(sm, uv: np.ndarray) -> np.ndarray:
    """Raw 1440 x 1080 RGB image with a Gaussian spot (sigma 6 px) at each raw pixel position."""
    v, u = np.mgrid[0:sm.height, 0:sm.width]
    img = np.zeros((sm.height, sm.width), np.float64)
    for x, y in uv:
        img += 250 * np.exp(-((u - x) ** 2 + (v - y) ** 2) / (2 * 6.0 ** 2))
    return np.repeat(np.clip(img, 0, 255).astype(np.uint8)[..., None], 3, axis=2)


def centroid(img: np.ndarray, near: np.ndarray, r: int = 6) -> np.ndarray:
    g = (img if img.ndim == 2 else img[..., 0]).astype(np.float64)
    x0, y0 = int(round(near[0])), int(round(near[1]))
    patch = g[y0 - r:y0 + r + 1, x0 - r:x0 + r + 1]
    yy, xx = np.mgrid[y0 - r:y0 + r + 1, x0 - r:x0 + r + 1]
    return np.array([(patch * xx).sum() / patch.sum(), (patch * yy).sum() / patch.sum()])


@pytest.mark.parametrize("size", [(448, 336), (640, 480), (448, 224)])
def test_rectified_points_land_where_the_rectified_intrinsics_say(size):
    sm = load_rig_stereo_model()
    rect = Rectifier(sm, *size)
    left = blob_image(sm, sm.project_raw(POINTS_LEFT, "left"))
    right = blob_image(sm, sm.project_raw(POINTS_LEFT, "right"))
    pair = rect.rectify(left, right)
    assert pair.left.shape == (size[1], size[0], 3) and pair.right.shape == (size[1], size[0])
    k = sm.rectified_intrinsics(*size)
    R_left = np.linalg.inv(sm.T_left_leftrect)[:3, :3]  # raw left -> rectified left
    p_rect = POINTS_LEFT @ R_left.T
    for p, img in ((p_rect, pair.left), (p_rect - [sm.baseline_m, 0, 0], pair.right)):
        expected = k.project(p)
        for e in expected:
            np.testing.assert_allclose(centroid(img, e), e, atol=0.05)  # a half-pixel convention slip is 0.16
    # rows correspond: the same point sits on the same row in both rectified images
    np.testing.assert_allclose(k.project(p_rect)[:, 1], k.project(p_rect - [sm.baseline_m, 0, 0])[:, 1])


def test_pyramid_and_full_paths_agree():
    sm = load_rig_stereo_model()
    rng = np.random.default_rng(0)
    raw = cv2.GaussianBlur((rng.random((sm.height, sm.width, 3)) * 255).astype(np.uint8), (0, 0), 3)
    a = Rectifier(sm, 448, 336).rectify(raw, raw)
    b = Rectifier(sm, 448, 336, method="full").rectify(raw, raw, full_left=True)
    inner = (slice(10, -10), slice(10, -10))
    assert np.abs(a.left.astype(int) - b.left.astype(int))[inner].mean() < 1.5
    assert np.abs(a.right.astype(int) - b.right.astype(int))[inner].mean() < 1.5
    assert b.left_full.shape == raw.shape and a.left_full is None
    with pytest.raises(ValueError, match="rectify_method"):
        Rectifier(sm, 448, 336, method="fast")
    with pytest.raises(ValueError, match="1440x1080"):
        Rectifier(sm, 448, 336).rectify(raw[:100], raw[:100])
