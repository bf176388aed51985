"""Reachability map: build (small), save/load, cache keys, position + optical-axis queries."""
from __future__ import annotations

import numpy as np
import pytest

from robot_model import xarm6
from robot_model.collision import CollisionModel
from robot_model.config import RobotConfig
from robot_model.fast_fk import frame_poses_batch, joint_origin_matrices
from robot_model.reachability import (ReachabilityFileError, ReachabilityMap, ReachabilityOptions,
                                      build_reachability_map, cache_path, fibonacci_directions, load_or_build)

N = 20_000


@pytest.fixture(scope="module")
def small_map():
    calls = []
    m = build_reachability_map(n_samples=N, progress=lambda d, t: calls.append((d, t)),
                               options=ReachabilityOptions(batch_size=N))
    assert calls[-1] == (N, N)
    return m


def test_fibonacci_directions_are_unit_and_spread():
    D = fibonacci_directions(64)
    np.testing.assert_allclose(np.linalg.norm(D, axis=1), 1.0)
    np.testing.assert_allclose(D.mean(axis=0), 0.0, atol=0.02)
    # every point of the sphere is within 20 deg of a lattice direction
    rng = np.random.default_rng(0)
    u = rng.normal(size=(2000, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    assert np.degrees(np.arccos(np.max(u @ D.T, axis=1))).max() < 20


def test_sampled_collision_free_poses_are_reachable(small_map):
    """Regenerate the build's samples (same seed, one batch) and query their exact camera poses."""
    cfg = RobotConfig()
    rng = np.random.default_rng(0)
    Q = rng.uniform(xarm6.JOINT_LOWER, xarm6.JOINT_UPPER, size=(N, 6))
    free = ~CollisionModel(cfg).in_collision_batch(Q)
    assert small_map.stats["n_collision_free"] == int(free.sum())
    T = frame_poses_batch(np.ascontiguousarray(Q[free][:300]), cfg.T_footprint_armbase, joint_origin_matrices(),
                          cfg.T_flange_camera)
    assert small_map.is_reachable_batch(T[:, :3, 3], T[:, :3, 2], tol_deg=0.0).all()
    assert small_map.is_reachable(T[0, :3, 3], T[0, :3, 2])
    assert small_map.is_reachable(T[0, :3, 3])  # any direction
    dirs = small_map.reachable_directions(T[0, :3, 3])
    assert len(dirs) >= 1 and np.max(dirs @ T[0, :3, 2]) > np.cos(np.radians(20))


def test_unreachable_positions_and_directions(small_map):
    assert not small_map.is_reachable([0.0, -2.5, 1.0])  # 2.4 m from the arm base
    assert not small_map.is_reachable([0.0, -0.095, 2.25])  # above the arm's reach (0.706 + ~1.1 m)
    assert not small_map.is_reachable([5.0, 5.0, 5.0])  # outside the grid
    # a voxel whose recorded directions do not cover every direction: a missing one is unreachable
    centers = small_map.reachable_voxel_centers()
    D = small_map.directions
    found = False
    for c in centers[:200]:
        have = small_map.reachable_directions(c)
        missing = [d for d in D if np.max(have @ d) < np.cos(np.radians(60))]
        if missing:
            assert not small_map.is_reachable(c, missing[0], tol_deg=5.0)
            assert small_map.is_reachable(c, have[0], tol_deg=5.0)
            found = True
            break
    assert found


def test_save_load_roundtrip(tmp_path, small_map):
    path = small_map.save(tmp_path / "reach.npz")
    loaded = ReachabilityMap.load(path)
    np.testing.assert_array_equal(loaded.masks, small_map.masks)
    np.testing.assert_array_equal(loaded.grid_min_index, small_map.grid_min_index)
    assert loaded.parameters == small_map.parameters
    assert loaded.parameters["n_samples"] == N and loaded.parameters["voxel_size_m"] == 0.04
    assert loaded.parameters_hash == small_map.parameters_hash
    assert loaded.n_reachable_voxels == small_map.n_reachable_voxels > 1000
    c, r = loaded.bounding_sphere()
    assert 0.5 < r < 2.0


def test_load_errors_name_the_file(tmp_path):
    with pytest.raises(ReachabilityFileError, match="no such reachability file"):
        ReachabilityMap.load(tmp_path / "missing.npz")
    bad = tmp_path / "bad.npz"
    np.savez(bad, something=np.zeros(3))
    with pytest.raises(ReachabilityFileError, match=str(bad)):
        ReachabilityMap.load(bad)


def test_cache_is_keyed_on_parameters(tmp_path):
    opts = ReachabilityOptions(n_samples=2000)
    p1 = cache_path(tmp_path, RobotConfig(), opts)
    p2 = cache_path(tmp_path, RobotConfig(base_mount_xyz_m=(0.0, -0.1, 0.7)), opts)
    p3 = cache_path(tmp_path, RobotConfig(), ReachabilityOptions(n_samples=3000))
    assert len({p1, p2, p3}) == 3
    m = load_or_build(tmp_path, RobotConfig(), opts)
    assert p1.exists()
    again = load_or_build(tmp_path, RobotConfig(), opts)  # loaded, not rebuilt
    np.testing.assert_array_equal(again.masks, m.masks)
    assert again.stats["build_time_s"] == m.stats["build_time_s"]


def test_options_validation():
    with pytest.raises(ValueError, match="voxel_size_m"):
        ReachabilityOptions(voxel_size_m=0)
    with pytest.raises(ValueError, match="n_directions"):
        ReachabilityOptions(n_directions=0)


def test_dilate_masks_ors_the_neighbourhood_without_wrapping():
    from robot_model.reachability import dilate_masks

    M = np.zeros((5, 5, 5, 1), np.uint64)
    M[0, 0, 0, 0] = 1
    M[4, 4, 4, 0] = 2
    D = dilate_masks(M, 1)
    assert D[1, 1, 1, 0] == 1 and D[0, 1, 0, 0] == 1
    assert D[3, 3, 3, 0] == 2
    assert D[2, 2, 2, 0] == 0  # two voxels from both
    assert D[4, 0, 0, 0] == 0 and D[0, 4, 4, 0] == 0  # no wrap-around
    np.testing.assert_array_equal(dilate_masks(M, 0), M)


def test_neighbourhood_query_is_a_superset(small_map):
    rng = np.random.default_rng(1)
    P = rng.uniform([-0.8, -1.2, 0.4], [0.8, 0.5, 1.8], size=(400, 3))
    A = rng.normal(size=(400, 3))
    with_n = small_map.is_reachable_batch(P, A)
    small_map.set_neighbor_voxels(0)
    try:
        without = small_map.is_reachable_batch(P, A)
    finally:
        small_map.set_neighbor_voxels(1)
    assert np.all(with_n[without])
    assert with_n.sum() > without.sum()
