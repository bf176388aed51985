"""Lifting: rectified back-projection into the map frame; unmeasured / far pixels are free-only rays."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from pipeline.perception.cloud import CloudOptions, lift_semantic_cloud


@dataclass
class K:
    fx: float = 100.0
    fy: float = 80.0
    cx: float = 9.5
    cy: float = 7.0
    width: int = 20
    height: int = 15


def pose() -> np.ndarray:
    """Camera looking along map +x (optical z -> map x, optical x -> map -y, optical y -> map -z)."""
    T = np.eye(4)
    T[:3, :3] = np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]], float)
    T[:3, 3] = [0.2, -0.1, 1.0]
    return T


def maps():
    k = K()
    depth = np.full((k.height, k.width), 0.5, np.float32)
    depth[0:5, :] = np.nan            # no disparity
    depth[5:8, :] = 3.0               # beyond the max range
    cls = np.full(depth.shape, -1, np.int32)
    conf = np.full(depth.shape, 0.3, np.float32)
    cls[3:12, 2:6], conf[3:12, 2:6] = 1, 0.8   # a detection, partly unmeasured, partly beyond range
    return k, depth, cls, conf


def test_measured_points_use_rectified_intrinsics_and_pose():
    k, depth, cls, conf = maps()
    cloud = lift_semantic_cloud(depth, cls, conf, k, pose(), CloudOptions(max_range_m=1.0))
    occ = cloud.occupied()
    assert len(occ) == 7 * k.width
    v, u = 10, 3
    p_cam = np.array([(u - k.cx) * 0.5 / k.fx, (v - k.cy) * 0.5 / k.fy, 0.5])
    p_map = pose()[:3, :3] @ p_cam + pose()[:3, 3]
    i = np.argmin(np.linalg.norm(occ.points_map - p_map, axis=1))
    np.testing.assert_allclose(occ.points_map[i], p_map, atol=1e-12)
    assert occ.class_ids[i] == 1 and occ.confidences[i] == np.float32(0.8)
    np.testing.assert_allclose(cloud.origin_map, [0.2, -0.1, 1.0])
    assert set(np.unique(occ.class_ids)) == {-1, 1}
    assert occ.pixel_index[i] == v * k.width + u


def test_background_rays_never_create_occupied_points():
    k, depth, cls, conf = maps()
    opts = CloudOptions(max_range_m=1.0)
    cloud = lift_semantic_cloud(depth, cls, conf, k, pose(), opts)
    free = cloud.free_only
    # every unmeasured background pixel and every beyond-range pixel is a free-only ray...
    n_unmeasured_bg = int((np.isnan(depth) & (cls == -1)).sum())
    n_beyond = int((depth == 3.0).sum())
    assert free.sum() == n_unmeasured_bg + n_beyond
    # ... ending exactly at max_range_m from the camera, labelled background, never an occupied endpoint
    r = np.linalg.norm(cloud.points_map[free] - cloud.origin_map, axis=1)
    np.testing.assert_allclose(r, opts.max_range_m, rtol=1e-9)
    assert np.all(cloud.class_ids[free] == -1) and np.all(cloud.confidences[free] == np.float32(0.3))
    # occupied endpoints are only measured, in-range pixels
    r_occ = np.linalg.norm(cloud.points_map[~free] - cloud.origin_map, axis=1)
    assert np.all(r_occ < opts.max_range_m)
    # unmeasured pixels inside the detection produced nothing
    assert len(cloud) == depth.size - int((np.isnan(depth) & (cls == 1)).sum())


def test_options_for_unmeasured_pixels_and_stride():
    k, depth, cls, conf = maps()
    c = lift_semantic_cloud(depth, cls, conf, k, pose(), CloudOptions(max_range_m=1.0,
                                                                      free_rays_for_unmeasured=False))
    assert c.free_only.sum() == int((depth == 3.0).sum())
    c = lift_semantic_cloud(depth, cls, conf, k, pose(), CloudOptions(max_range_m=1.0,
                                                                      drop_unmeasured_detections=False))
    assert len(c) == depth.size
    c = lift_semantic_cloud(depth, cls, conf, k, pose(), CloudOptions(max_range_m=1.0, stride_px=2))
    assert len(c) <= depth[::2, ::2].size
    with pytest.raises(ValueError, match="stride_px"):
        CloudOptions(stride_px=0)
    with pytest.raises(ValueError, match="background_confidence"):
        CloudOptions(background_confidence=1.5)
