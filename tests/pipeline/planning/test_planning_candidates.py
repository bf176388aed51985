"""Candidate generation on the paper's geometry (UPSTREAM.md §2.2, §2.4)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.planning.candidates import (
    SOURCE_CAP,
    SOURCE_FRONTIER,
    SOURCE_GRID,
    CandidateOptions,
    cap_directions,
    cap_rotations,
    grid_with_caps,
    hemisphere_views,
    lawnmower_order,
    midplane_grid,
)
from pipeline.planning.clustering import cluster_count, cluster_targets, kmeans, sphere_prefilter
from pipeline.planning.geometry import (
    PAPER_START_CAMERA_POSITION,
    PAPER_START_CAMERA_ROTATION,
    paper_start_pose,
    rotation_between,
)
from pipeline.planning.rays import PlanningCameraOptions, RayPatternOptions, ray_directions_cam, ray_pixels

# ROI boxes of the paper's experiments (UPSTREAM.md §5.2) and the grid sizes its code produced (§2.2).
PAPER_ROIS = {
    "lab": ((-0.6, -1.4, 0.1), (0.6, -0.6, 2.0), 55),
    "tree1": ((-0.55, -1.55, 0.1), (0.55, -0.45, 2.0), 55),
    "tree2": ((-0.5, -1.5, 0.1), (0.5, -0.5, 1.9), 50),
    "tree3": ((-0.4, -1.4, 0.1), (0.4, -0.6, 2.0), 44),
    "tree4": ((-0.5, -1.5, 0.1), (0.5, -0.5, 1.7), 45),
    "tree5": ((-0.8, -1.6, 0.1), (0.8, -0.4, 1.2), 42),
}
CAM = PlanningCameraOptions()
OPT = CandidateOptions()


@pytest.mark.parametrize("name", sorted(PAPER_ROIS))
def test_midplane_grid_sizes_match_the_paper(name):
    lo, hi, expected = PAPER_ROIS[name]
    g = midplane_grid(np.array(lo), np.array(hi), PAPER_START_CAMERA_POSITION, CAM, OPT)
    assert len(g.positions) == expected
    assert g.normal_axis == 1                       # XZ plane: the tree is along -y
    assert g.distance_m == pytest.approx(0.513)
    # footprint 0.425 x 0.323 m, spacing 0.246 x 0.187 m (UPSTREAM.md §2.2)
    assert g.footprint_m == pytest.approx((0.425, 0.3235), abs=1e-3)
    assert g.spacing_m == pytest.approx((0.2465, 0.1876), abs=1e-3)
    # all camera positions on the start camera's plane y = -0.487, centred on the ROI midpoint
    assert np.allclose(g.positions[:, 1], -0.487)
    mid = 0.5 * (np.array(lo) + np.array(hi))
    assert np.allclose(g.positions[:, [0, 2]].mean(axis=0), mid[[0, 2]])


def test_tree5_grid_is_7_by_6():
    lo, hi, _ = PAPER_ROIS["tree5"]
    g = midplane_grid(np.array(lo), np.array(hi), PAPER_START_CAMERA_POSITION, CAM, OPT)
    assert g.shape == (7, 6)


def test_lawnmower_order_is_boustrophedon_top_row_first():
    lo, hi, _ = PAPER_ROIS["tree1"]
    g = midplane_grid(np.array(lo), np.array(hi), PAPER_START_CAMERA_POSITION, CAM, OPT)
    p = g.positions.reshape(11, 5, 3)              # 11 rows of 5
    z_rows = p[:, 0, 2]
    assert np.all(np.diff(z_rows) < 0)             # rows top to bottom
    assert np.allclose(p[:, :, 2], z_rows[:, None])
    for r in range(11):
        dx = np.diff(p[r, :, 0])
        assert np.all(dx < 0) if r % 2 == 0 else np.all(dx > 0)   # x descending, then reversed
    # consecutive poses are one grid step apart (never a jump across the tree)
    steps = np.linalg.norm(np.diff(g.positions, axis=0), axis=1)
    assert np.max(steps) == pytest.approx(max(g.spacing_m), abs=1e-9)


def test_lawnmower_rows_tolerate_rounding_noise():
    pos = np.array([[0.0, 0, 1.0], [1.0, 0, 1.0 + 1e-7], [0.0, 0, 0.5], [1.0, 0, 0.5 - 1e-7]])
    order = lawnmower_order(pos, horizontal_axis=0, row_tolerance_m=1e-4)
    assert order.tolist() == [1, 0, 2, 3]


def test_yz_plane_when_the_tree_is_along_x():
    g = midplane_grid(np.array([0.5, -0.5, 0.1]), np.array([1.5, 0.5, 1.1]), np.array([0.0, 0.0, 0.6]), CAM, OPT)
    assert g.normal_axis == 0
    assert np.allclose(g.positions[:, 0], 0.0)
    assert g.distance_m == pytest.approx(1.0)


def test_cap_has_18_directions_at_0_30_60_degrees():
    d = cap_directions(60.0, 30.0)
    assert d.shape == (18, 3)
    assert np.allclose(np.linalg.norm(d, axis=1), 1.0)
    tilt = np.degrees(np.arccos(np.clip(d[:, 2], -1, 1)))
    assert np.allclose(tilt[0], 0.0)
    assert np.allclose(tilt[1:7], 30.0) and np.allclose(tilt[7:], 60.0)
    # odd ring offset by pi/6, even ring not
    phi30 = np.degrees(np.arctan2(d[1:7, 1], d[1:7, 0])) % 360
    phi60 = np.degrees(np.arctan2(d[7:, 1], d[7:, 0])) % 360
    assert np.allclose(np.sort(phi30), 30.0 + 60.0 * np.arange(6))
    assert np.allclose(np.sort(phi60), 360.0 / 11 * np.arange(11))


def test_cap_rotations_tilt_the_start_axis_by_the_shortest_arc():
    R0 = PAPER_START_CAMERA_ROTATION
    Rs = cap_rotations(R0, OPT)
    assert Rs.shape == (18, 3, 3)
    assert np.allclose(np.einsum("nji,njk->nik", Rs, Rs), np.eye(3), atol=1e-12)
    assert np.allclose(np.linalg.det(Rs), 1.0)
    dirs = cap_directions(60.0, 30.0) @ R0.T        # directions in the map frame
    assert np.allclose(Rs[:, :, 2], dirs, atol=1e-12)
    # shortest arc: the rotation between R0 and R_k has angle == the tilt
    rel = np.einsum("ij,njk->nik", R0.T, Rs)
    ang = np.degrees(np.arccos(np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1, 1)))
    assert np.allclose(ang, np.degrees(np.arccos(np.clip(dirs @ R0[:, 2], -1, 1))), atol=1e-6)


def test_grid_with_caps_gives_990_candidates_for_tree1():
    lo, hi, _ = PAPER_ROIS["tree1"]
    g = midplane_grid(np.array(lo), np.array(hi), PAPER_START_CAMERA_POSITION, CAM, OPT)
    c = grid_with_caps(g.positions, PAPER_START_CAMERA_ROTATION, OPT)
    assert len(c) == 990
    assert np.count_nonzero(c.source == SOURCE_GRID) == 55
    assert np.count_nonzero(c.source == SOURCE_CAP) == 935
    # the tilt-0 candidate of every grid position is the start orientation
    assert np.allclose(c.T_map_cam[c.source == SOURCE_GRID, :3, :3], PAPER_START_CAMERA_ROTATION)
    assert np.allclose(c.T_map_cam[::18, :3, 3], g.positions)


def test_hemisphere_views_look_at_the_centroid_from_the_robot_side():
    rng = np.random.default_rng(3)
    cents = np.array([[0.0, -1.0, 1.0], [0.3, -1.1, 0.6]])
    v = hemisphere_views(cents, PAPER_START_CAMERA_ROTATION, OPT, rng, SOURCE_FRONTIER)
    assert len(v) == 14 and np.all(v.source == SOURCE_FRONTIER)
    z0 = PAPER_START_CAMERA_ROTATION[:, 2]
    for k, c in enumerate(cents):
        T = v.T_map_cam[v.group == k]
        assert len(T) == 7
        off = c - T[:, :3, 3]
        r = np.linalg.norm(off, axis=1)
        assert np.all((r >= 0.3 - 1e-9) & (r <= 0.5 + 1e-9))
        assert np.allclose(T[:, :3, 2], off / r[:, None], atol=1e-9)     # optical axis at the centroid
        assert np.all((T[:, :3, 3] - c) @ z0 <= 1e-9)                    # on the robot side
        pair = np.linalg.norm(T[:, None, :3, 3] - T[None, :, :3, 3], axis=2) + np.eye(7)
        assert np.min(pair) >= 0.05
        R = T[:, :3, :3]
        assert np.allclose(np.einsum("nji,njk->nik", R, R), np.eye(3), atol=1e-9)


def test_hemisphere_spacing_limits_views_when_impossible():
    opt = CandidateOptions(view_radius_min_m=0.3, view_radius_max_m=0.3, view_theta_sigma_rad=0.0,
                           view_min_spacing_m=0.05, view_max_attempts=50)
    v = hemisphere_views(np.zeros((1, 3)), np.eye(3), opt, np.random.default_rng(0), SOURCE_FRONTIER)
    assert len(v) == 1          # sigma 0: every draw is the same point; spacing rejects the rest


def test_rotation_between_handles_antiparallel():
    a = np.array([[0.0, 0, 1], [0.0, 0, 1], [1.0, 0, 0]])
    b = np.array([[0.0, 0, -1], [0.0, 1, 0], [1.0, 0, 0]])
    R = rotation_between(a, b)
    assert np.allclose(np.einsum("nij,nj->ni", R, a), b)
    assert np.allclose(np.linalg.det(R), 1.0)


def test_kmeans_count_and_seeded_recovery():
    assert cluster_count(0, 100) == 0
    assert cluster_count(99, 100) == 1
    assert cluster_count(250, 100) == 2
    rng = np.random.default_rng(1)
    a = rng.normal([0, 0, 0], 0.01, (150, 3))
    b = rng.normal([1, 0, 0], 0.01, (150, 3))
    pts = np.vstack([a, b])
    c1 = cluster_targets(pts, 100, seed=42)
    c2 = cluster_targets(pts, 100, seed=42)
    assert c1.shape == (3, 3)
    assert np.array_equal(c1, c2)                      # seeded: deterministic
    centres, labels = kmeans(pts, 2, seed=42)
    centres = centres[np.argsort(centres[:, 0])]
    assert np.allclose(centres[0], a.mean(axis=0), atol=1e-9)
    assert np.allclose(centres[1], b.mean(axis=0), atol=1e-9)


def test_sphere_prefilter_keeps_points_within_margin():
    pts = np.array([[0.0, 0, 0.5], [0.0, 0, 1.19], [0.0, 0, 1.21]])
    keep = sphere_prefilter(pts, np.zeros(3), 1.0, 0.2)
    assert keep.tolist() == [True, True, False]
    assert sphere_prefilter(pts, None, None, 0.2).all()


def test_paper_ray_pattern_is_32_off_centre_rays():
    px = ray_pixels(CAM, RayPatternOptions())
    assert len(px) == 32
    assert sorted(set(px[:, 0])) == [0, 63, 126, 189, 252, 315, 378, 441]
    assert sorted(set(px[:, 1])) == [0, 63, 126, 189]
    assert CAM.fx == pytest.approx(540.8, abs=0.1) and CAM.fy == pytest.approx(355.2, abs=0.1)
    d = ray_directions_cam(CAM, RayPatternOptions())
    assert np.allclose(np.linalg.norm(d, axis=1), 1.0)
    # the corner ray (0, 0) points up-left at the half FOV angles
    expected = math.degrees(math.atan(223.5 / 224 * math.tan(math.radians(22.5))))
    assert math.degrees(math.atan2(-d[0, 0], d[0, 2])) == pytest.approx(expected, abs=1e-9)
    # not centred: pixels start at 0, so the mean ray leans left (-x) and up (-y)
    assert d[:, 0].mean() < -0.004 and d[:, 1].mean() < -0.04


def test_centered_dense_pattern_is_symmetric():
    d = ray_directions_cam(CAM, RayPatternOptions(pattern="centered", grid_u=16, grid_v=8))
    assert d.shape == (128, 3)
    assert np.allclose(d[:, :2].mean(axis=0), 0.0, atol=1e-12)


def test_options_validation_names_the_field():
    with pytest.raises(ValueError, match="overlap"):
        CandidateOptions(overlap=1.0)
    with pytest.raises(ValueError, match="view_radius_min_m"):
        CandidateOptions(view_radius_min_m=0.6)
    with pytest.raises(ValueError, match="pattern"):
        RayPatternOptions(pattern="spiral")
    with pytest.raises(ValueError, match="hfov_deg"):
        PlanningCameraOptions(hfov_deg=0.0)


def test_start_pose_is_a_right_handed_camera_looking_along_minus_y():
    T = paper_start_pose()
    assert np.allclose(T[:3, 2], [0, -1, 0]) and np.allclose(T[:3, 0], [-1, 0, 0])
    assert np.linalg.det(T[:3, :3]) == pytest.approx(1.0)
