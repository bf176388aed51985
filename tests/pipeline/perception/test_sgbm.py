"""SGBM depth on an exact synthetic rectified pair (planes and a thin rod at known depths)."""
from __future__ import annotations

import numpy as np
import pytest

from pipeline.perception.sgbm import SgbmMatcher, SgbmOptions, disparity_range
from pipeline.perception.stereo import disparity_to_depth, filter_speckles

from .synthetic_stereo import SyntheticScene, render_pair, render_scene


@pytest.fixture(scope="module")
def scene_pair():
    scene = SyntheticScene(width=448, height=336, f_px=539.4, baseline_m=0.0604)
    left, right, depth = render_pair(scene)
    return scene, left, right, depth


def test_disparity_range_covers_working_depths():
    d_min, num = disparity_range(539.4, 0.0604, 0.25, 1.2)
    fb = 539.4 * 0.0604
    assert num % 16 == 0
    assert d_min <= fb / 1.2 and d_min + num - 1 >= fb / 0.25


def test_sgbm_depth_matches_known_geometry(scene_pair):
    scene, left, right, z_true = scene_pair
    matcher = SgbmMatcher(SgbmOptions(), scene.f_px, scene.baseline_m)
    disparity = matcher.compute(left, right)
    assert disparity.dtype == np.float32 and disparity.shape == z_true.shape
    z = disparity_to_depth(disparity, scene.f_px, scene.baseline_m)
    valid = np.isfinite(z)
    rel = np.abs(z - z_true) / z_true
    # over the whole image: most pixels measured, and measured ones right within 2 %
    assert valid.mean() > 0.8
    assert np.mean(rel[valid] < 0.02) > 0.97
    for z_surface, min_valid in ((scene.z_back_m, 0.75), (scene.z_box_m, 0.95), (scene.z_rod_m, 0.85)):
        on = z_true == z_surface
        assert valid[on].mean() > min_valid, z_surface
        assert np.median(rel[on & valid]) < 0.01, z_surface


def test_thin_rod_keeps_its_depth_and_width(scene_pair):
    """The 12 mm rod at 0.6 m (~11 px wide here) must come out as a rod, not merged into the background."""
    scene, left, right, z_true = scene_pair
    z = disparity_to_depth(SgbmMatcher(SgbmOptions(), scene.f_px, scene.baseline_m).compute(left, right),
                           scene.f_px, scene.baseline_m)
    rod = z_true == scene.z_rod_m
    near_rod = np.abs(z - scene.z_rod_m) < 0.02 * scene.z_rod_m
    # the rod's pixels read the rod's depth; at most a couple of pixels of fattening on each side per row
    assert np.mean(near_rod[rod]) > 0.85
    fattening_px = (near_rod & ~rod).sum(axis=1).mean()
    assert fattening_px < 3.0


def test_left_columns_without_a_possible_match_are_empty(scene_pair):
    scene, left, right, _ = scene_pair
    matcher = SgbmMatcher(SgbmOptions(), scene.f_px, scene.baseline_m)
    d = matcher.compute(left, right)
    u = np.arange(d.shape[1])[None, :]
    assert not np.any(d > u)  # a match would lie left of the right image
    assert not np.any(d[:, : matcher.min_disparity] > 0)


def test_filter_speckles_removes_small_blobs_only():
    d = np.full((60, 80), 40.0, np.float32)
    d[10:13, 10:13] = 70.0  # 9 px island
    d[30:50, 30:60] = 55.0  # 600 px region
    d[0, 0] = -3.0
    out = filter_speckles(d, max_speckle_size_px=50, max_diff_px=1.0)
    assert np.all(out[10:13, 10:13] == 0)
    assert np.all(out[30:50, 30:60] == 55.0)
    assert out[0, 0] == 0 and out[5, 40] == 40.0
    assert np.array_equal(filter_speckles(d, 0, 1.0)[5:], np.clip(d, 0, None)[5:])


@pytest.mark.parametrize("kwargs, field", [({"block_size_px": 4}, "block_size_px"),
                                           ({"min_depth_m": 1.0, "max_depth_m": 0.5}, "min_depth_m"),
                                           ({"mode": "fast"}, "mode"),
                                           ({"p1_per_pixel": 40, "p2_per_pixel": 32}, "p1_per_pixel")])
def test_options_are_validated(kwargs, field):
    with pytest.raises(ValueError, match=field):
        SgbmOptions(**kwargs)


def test_textureless_background_gets_no_phantom_depth():
    """A flat dark background (like the flash-lit night behind a tree) beside a textured rod: without the
    texture filter SGBM smears the rod's disparity into the background; with it those pixels stay empty."""
    scene = SyntheticScene(width=448, height=336, f_px=539.4, baseline_m=0.0604, box_xy_m=(0, 0, 0, 0))
    r = render_scene(scene)
    left, right, z_true = r["left"], r["right"], r["depth_left"]
    rng = np.random.default_rng(0)
    for img, surface in ((left, r["surface_left"]), (right, r["surface_right"])):
        bg = surface == 0
        img[bg] = 12 + rng.integers(0, 2, size=(int(bg.sum()), 1), dtype=np.uint8)  # 12 DN +- sensor noise
    flat = r["surface_left"] == 0
    on = SgbmMatcher(SgbmOptions(), scene.f_px, scene.baseline_m).compute(left, right)
    off = SgbmMatcher(SgbmOptions(texture_threshold_dn=0), scene.f_px, scene.baseline_m).compute(left, right)
    inner = flat.copy()
    inner[:, :60] = False
    assert (off[inner] > 0).mean() > 2 * (on[inner] > 0).mean()
    assert (on[inner] > 0).mean() < 0.05
    rod = z_true == scene.z_rod_m
    assert (on[rod] > 0).mean() > 0.8  # the textured rod keeps its disparities
