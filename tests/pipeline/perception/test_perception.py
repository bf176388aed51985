"""The whole per-capture chain (calib's StereoModel rectification -> SGBM -> detector -> semantic cloud) on an
exact synthetic capture from an ideal (distortion-free, already rectified) rig."""
from __future__ import annotations

import numpy as np
import pytest

from calib.camera_info import CameraInfo
from calib.stereo_model import StereoModel
from pipeline.perception import (OracleOptions, Perception, PerceptionConfig, StereoFrame, YoloSegOptions)
from pipeline.perception.errors import FrameError, PerceptionError

from .onnx_graphs import constant_yolo_graph
from .synthetic_stereo import SyntheticScene, render_scene

FULL_W, FULL_H, F_FULL, B = 896, 672, 1078.8, 0.0604
PATCH = (-0.08, -0.04, -0.04, 0.0)  # x1, y1, x2, y2 (m) of a symptom patch on the box face (z = 0.45 m)


def ideal_stereo_model() -> StereoModel:
    K = np.array([[F_FULL, 0, (FULL_W - 1) / 2], [0, F_FULL, (FULL_H - 1) / 2], [0, 0, 1]])
    P_left = np.hstack([K, np.zeros((3, 1))])
    P_right = P_left.copy()
    P_right[0, 3] = -F_FULL * B
    mk = lambda name, P: CameraInfo(name, FULL_W, FULL_H, K, np.zeros(5), np.eye(3), P)  # noqa: E731
    return StereoModel(mk("ideal_left", P_left), mk("ideal_right", P_right))


def T_map_cam() -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]], float)  # looking along map +x
    T[:3, 3] = [0.3, 0.1, 0.9]
    return T


@pytest.fixture(scope="module")
def capture():
    scene = SyntheticScene(width=FULL_W, height=FULL_H, f_px=F_FULL, baseline_m=B)
    r = render_scene(scene)
    x1, y1, x2, y2 = PATCH
    on_patch = (r["surface_left"] == 1) & (r["X_left"] >= x1) & (r["X_left"] < x2) & (r["Y_left"] >= y1) \
        & (r["Y_left"] < y2)
    ids = np.full((FULL_H, FULL_W), -1, np.int32)
    ids[r["surface_left"] == 2] = 3  # the rod: bark, not a symptom
    ids[on_patch] = 7
    frame = StereoFrame(capture_id=12, stamp_ns=1_000_000_123, left=r["left"], right=r["right"],
                        T_map_cam=T_map_cam(), instance_ids=ids, instance_classes={7: 1, 3: 5}, simulated=True)
    return scene, frame


def patch_points_map(n=200):
    x1, y1, x2, y2 = PATCH
    rng = np.random.default_rng(0)
    p = np.stack([rng.uniform(x1, x2, n), rng.uniform(y1, y2, n), np.full(n, 0.45)], axis=1)
    return p @ T_map_cam()[:3, :3].T + T_map_cam()[:3, 3]


def test_oracle_chain_puts_the_symptom_where_it_is(capture):
    scene, frame = capture
    cfg = PerceptionConfig(oracle=OracleOptions(p_detect_max=1.0, detect_quality_exponent=1e-9,
                                                confusion_max=0.0, fp_rate_per_image=0.0))
    result = Perception(cfg, ideal_stereo_model()).process(frame)
    assert set(result.timings_s) == {"rectify", "stereo", "detection", "lifting", "total"}
    assert result.simulated and result.cloud.simulated and result.cloud.capture_id == 12
    assert result.left_rect.shape == (336, 448, 3) and result.depth_m.shape == (336, 448)
    (det,) = result.detections
    assert det.class_id == 1 and det.simulated and det.score >= 0.3
    cloud = result.cloud
    np.testing.assert_allclose(cloud.origin_map, T_map_cam()[:3, 3])
    sym = (cloud.class_ids == 1) & ~cloud.free_only
    assert sym.sum() > 100
    pts = cloud.points_map[sym]
    # every symptom point lies on the patch (within 1 cm incl. the mask's pixel edges) ...
    ref = patch_points_map(4000)
    nearest = np.min(np.linalg.norm(pts[:, None, :] - ref[None, ::4, :], axis=2), axis=1)
    assert np.percentile(nearest, 95) < 0.01
    # ... and their centroid is the patch centre within 5 mm
    centre = np.array([(PATCH[0] + PATCH[2]) / 2, (PATCH[1] + PATCH[3]) / 2, 0.45])
    centre_map = T_map_cam()[:3, :3] @ centre + T_map_cam()[:3, 3]
    assert np.linalg.norm(pts.mean(axis=0) - centre_map) < 0.005
    # the rod is bark: it is occupied but background-labelled
    assert not np.any(cloud.class_ids == 5)


def test_yolo_chain_scales_full_resolution_detections(capture, tmp_path):
    scene, frame = capture
    # a constant YOLO26 output: one class-1 box over the patch's image region, full mask
    f, cx, cy = F_FULL, (FULL_W - 1) / 2, (FULL_H - 1) / 2
    x1, y1, x2, y2 = PATCH
    box = np.array([f * x1 / 0.45 + cx, f * y1 / 0.45 + cy, f * x2 / 0.45 + cx, f * y2 / 0.45 + cy])
    r = 256 / FULL_W
    rows = np.zeros((1, 300, 38), np.float32)
    rows[0, 0, :6] = [box[0] * r, box[1] * r + 32, box[2] * r, box[3] * r + 32, 0.77, 1]
    rows[0, 0, 6] = 1.0
    protos = np.zeros((1, 32, 64, 64), np.float32)
    protos[0, 0] = 10.0
    model = constant_yolo_graph(tmp_path / "y.onnx", rows, protos, (256, 256),
                                {"end2end": "True", "names": "{0: 'shepherds_crook', 1: 'canker'}"})
    cfg = PerceptionConfig(detector="yolo", yolo=YoloSegOptions(model_path=str(model)))
    result = Perception(cfg, ideal_stereo_model()).process(frame)
    (det,) = result.detections
    np.testing.assert_allclose(det.box_xyxy, box * 0.5, atol=0.05)
    assert not det.simulated and det.score == pytest.approx(0.77)
    sym = (result.cloud.class_ids == 1) & ~result.cloud.free_only
    z_cam = (result.cloud.points_map[sym] - T_map_cam()[:3, 3]) @ T_map_cam()[:3, :3][:, 2]
    assert sym.sum() > 100 and np.median(np.abs(z_cam - 0.45)) < 0.005


def test_oracle_refuses_a_real_capture_and_frames_are_validated(capture):
    _, frame = capture
    real = StereoFrame(1, 0, frame.left, frame.right, np.eye(4))
    with pytest.raises(PerceptionError, match="only runs on simulated captures"):
        Perception(PerceptionConfig(), ideal_stereo_model()).process(real)
    with pytest.raises(FrameError, match="T_map_cam"):
        StereoFrame(1, 0, frame.left, frame.right, np.eye(3))
    with pytest.raises(FrameError, match="instance_ids"):
        StereoFrame(1, 0, frame.left, frame.right, np.eye(4), instance_ids=np.zeros((4, 4), np.int32),
                    instance_classes={})
    with pytest.raises(ValueError, match="detector"):
        PerceptionConfig(detector="magic")
