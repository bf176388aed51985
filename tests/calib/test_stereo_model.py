"""Stereo model of the rig: rows agree after rectification, P-based intrinsics, maps, labels, bad pairs."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from calib.camera_info import RIG_LEFT, RIG_RIGHT, CalibrationError, load_camera_info
from calib.stereo_model import StereoModel, load_rig_stereo_model

PROC = (448, 224)  # the paper's processing resolution (anisotropic scaling)

# Known 3D points in the raw left optical frame (m), spread over the image and depths 0.3-1.5 m.
POINTS = np.array([
    [0.0, 0.0, 0.5],
    [0.15, -0.10, 0.6],
    [-0.12, 0.09, 0.4],
    [0.30, 0.20, 1.5],
    [-0.05, -0.08, 0.3],
])


@pytest.fixture(scope="module")
def model() -> StereoModel:
    return load_rig_stereo_model()


def test_baseline_and_extrinsics(model):
    assert model.baseline_m == pytest.approx(104.72209 / 1733.85896, rel=1e-9)
    assert model.baseline_m == pytest.approx(0.0604, abs=1e-4)
    T = model.T_left_right
    assert np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-5)
    # The right camera sits ~baseline along +x of the left camera.
    assert np.linalg.norm(T[:3, 3]) == pytest.approx(model.baseline_m, rel=1e-6)  # R given to 8 digits
    assert T[0, 3] > 0.99 * model.baseline_m


def test_known_points_land_on_same_row(model):
    """Project through each raw camera (K, D and the stereo extrinsics), rectify: rows match, and the
    rectified pixel equals the rectified-P projection of the point in the rectified left frame."""
    uv_l = model.rectify_points(model.project_raw(POINTS, "left"), "left")
    uv_r = model.rectify_points(model.project_raw(POINTS, "right"), "right")
    np.testing.assert_allclose(uv_l[:, 1], uv_r[:, 1], atol=1e-3)
    p_rect = (model.T_left_leftrect[:3, :3].T @ POINTS.T).T
    k = model.rectified_intrinsics()
    np.testing.assert_allclose(uv_l, k.project(p_rect), atol=1e-3)
    # Disparity gives the depth along the rectified axis: Z = f B / d.
    z = model.depth_from_disparity(uv_l[:, 0] - uv_r[:, 0])
    np.testing.assert_allclose(z, p_rect[:, 2], rtol=1e-5)
    # Back-projection with the rectified P recovers the point; the raw K would be off by centimetres.
    back = k.back_project(uv_l[:, 0], uv_l[:, 1], z)
    np.testing.assert_allclose(back, p_rect, atol=1e-5)
    raw_k = model.left.K
    x_with_raw_k = (uv_l[:, 0] - raw_k[0, 2]) * z / raw_k[0, 0]
    assert np.max(np.abs(x_with_raw_k - p_rect[:, 0])) > 0.01


def test_scaled_points_land_on_same_row(model):
    uv_l = model.rectify_points(model.project_raw(POINTS, "left"), "left", *PROC)
    uv_r = model.rectify_points(model.project_raw(POINTS, "right"), "right", *PROC)
    np.testing.assert_allclose(uv_l[:, 1], uv_r[:, 1], atol=1e-3)
    k = model.rectified_intrinsics(*PROC)
    assert (k.width, k.height) == PROC
    assert k.fx == pytest.approx(1733.85896 * 448 / 1440) and k.fy == pytest.approx(1733.85896 * 224 / 1080)


def _blob_image(model, uv, shape, sigma=2.5):
    h, w = shape
    yy, xx = np.mgrid[0:h, 0:w]
    img = np.zeros((h, w), np.float64)
    for u, v in uv:
        img += 250.0 * np.exp(-((xx - u) ** 2 + (yy - v) ** 2) / (2 * sigma ** 2))
    return np.clip(img, 0, 255).astype(np.uint8)


def _centroid(img, around, r):
    u0, v0 = np.rint(around).astype(int)
    win = img[v0 - r:v0 + r + 1, u0 - r:u0 + r + 1].astype(np.float64)
    win = np.where(win > 0.1 * win.max(), win, 0.0)
    yy, xx = np.mgrid[v0 - r:v0 + r + 1, u0 - r:u0 + r + 1]
    return np.array([(xx * win).sum() / win.sum(), (yy * win).sum() / win.sum()])


@pytest.mark.parametrize("size", [None, PROC])
def test_rectified_images_put_a_point_on_the_same_row(model, size):
    """A dot drawn at a known 3D point's raw projections appears on the same row of both rectified
    images, where the (scaled) rectified P predicts it."""
    p = POINTS[1:2]
    shape = (model.height, model.width)
    left = _blob_image(model, model.project_raw(p, "left"), shape)
    right = _blob_image(model, model.project_raw(p, "right"), shape)
    rl, rr = model.rectify_pair(np.dstack([left] * 3), np.dstack([right] * 3), size=size)
    w, h = size or model.size
    assert rl.shape == rr.shape == (h, w, 3) and rl.dtype == np.uint8
    k = model.rectified_intrinsics(w, h)
    p_rect = (model.T_left_leftrect[:3, :3].T @ p.T).T
    exp_l = k.project(p_rect)[0]
    exp_r = exp_l - np.array([k.fx * model.baseline_m / p_rect[0, 2], 0.0])
    r = 12 if size is None else 5
    cl, cr = _centroid(rl[..., 0], exp_l, r), _centroid(rr[..., 0], exp_r, r)
    tol = 0.2
    assert abs(cl[1] - cr[1]) < tol
    np.testing.assert_allclose(cl, exp_l, atol=tol)
    np.testing.assert_allclose(cr, exp_r, atol=tol)


def test_maps_built_once(model):
    m1 = model._maps["left"][0]
    img = np.zeros((model.height, model.width, 3), np.uint8)
    model.rectify_pair(img, img, size=PROC)
    model.rectify_pair(img, img)
    assert model._maps["left"][0] is m1


def test_rectify_labels_nearest(model):
    shape = (model.height, model.width)
    labels = np.full(shape, -1, np.int32)
    uv = model.project_raw(POINTS[:3], "left")
    for i, (u, v) in enumerate(uv):
        u, v = int(round(u)), int(round(v))
        labels[v - 20:v + 21, u - 20:u + 21] = 1000 + i
    out = model.rectify_labels(labels, size=PROC)
    assert out.dtype == np.int32 and out.shape == (PROC[1], PROC[0])
    assert set(np.unique(out)) <= {-1, 1000, 1001, 1002}  # never blended
    k = model.rectified_intrinsics(*PROC)
    p_rect = (model.T_left_leftrect[:3, :3].T @ POINTS[:3].T).T
    for i, (u, v) in enumerate(np.rint(k.project(p_rect)).astype(int)):
        assert out[v, u] == 1000 + i
    assert model.rectify_labels(labels, size=PROC) is not out  # cached maps, fresh output
    assert PROC in model._label_maps


def test_wrong_image_size_is_rejected(model):
    with pytest.raises(ValueError, match="left image: expected 1440x1080"):
        model.rectify(np.zeros((224, 448, 3), np.uint8), "left")


def test_bad_pairs():
    left, right = load_camera_info(RIG_LEFT), load_camera_info(RIG_RIGHT)
    with pytest.raises(CalibrationError, match="left camera must have Tx = Ty = 0"):
        StereoModel(right, left)
    flipped = dataclasses.replace(right, P=np.array(right.P) * np.array([[1, 1, 1, -1], [1, 1, 1, 1], [1, 1, 1, 1]]))
    with pytest.raises(CalibrationError, match="left and right swapped"):
        StereoModel(left, flipped)
    other_f = dataclasses.replace(right, P=np.array(right.P) * np.array([[1.01], [1], [1]]))
    with pytest.raises(CalibrationError, match="rectified fx differs"):
        StereoModel(left, other_f)
    small = dataclasses.replace(right, width=1439)
    with pytest.raises(CalibrationError, match="image_width/image_height") as ei:
        StereoModel(left, small)
    assert "firefly_right.yaml" in str(ei.value)
