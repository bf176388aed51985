"""Collision model: self, base, ground and voxel-map obstacles; compiled kernels vs brute force."""
from __future__ import annotations

import numpy as np
import pytest

from robot_model import xarm6
from robot_model.collision import (CollisionModel, CollisionOptions, _seg_seg_dist2, _sphere_hits_grid)
from robot_model.config import RobotConfig
from robot_model.fast_fk import frame_poses_batch, joint_origin_matrices
from robot_model.kinematics import RobotModel
from tests.robot_model.voxel_blocks import voxel_block


@pytest.fixture(scope="module")
def cm():
    return CollisionModel()


@pytest.fixture(scope="module")
def model():
    return RobotModel()


def test_home_and_zero_are_free(cm):
    assert not cm.in_collision(xarm6.HOME_Q)
    assert not cm.in_collision(np.zeros(6))
    assert cm.is_valid(xarm6.HOME_Q)


def test_self_collision_pairs_exclude_adjacent_links(cm):
    names = {c.name: c.link for c in cm.capsules}
    assert cm.self_collision_pairs
    for a, b in cm.self_collision_pairs:
        assert abs(names[a] - names[b]) > 1
    # the arm folded down onto its own base column
    parts = cm.colliding_parts(np.array([0.0, 2.0, 0.0, 0.0, 0.0, 0.0]))
    assert "self:base_column/forearm" in parts
    assert cm.in_collision(np.array([0.0, 2.0, 0.0, 0.0, 0.0, 0.0]))


def test_mobile_base_and_ground(cm):
    q_back_down = np.array([np.pi, 1.0, -0.5, 0.0, 0.0, 0.0])  # camera down onto the deck behind the arm
    assert "base:stereo_camera" in cm.colliding_parts(q_back_down)
    assert cm.in_collision(q_back_down)
    high_ground = CollisionModel(RobotConfig(ground_z_m=1.3))
    assert high_ground.in_collision(xarm6.HOME_Q)
    assert any(p.startswith("ground:") for p in high_ground.colliding_parts(xarm6.HOME_Q))


def test_batch_equals_single(cm):
    rng = np.random.default_rng(5)
    Q = rng.uniform(xarm6.JOINT_LOWER, xarm6.JOINT_UPPER, size=(300, 6))
    batch = cm.in_collision_batch(Q)
    single = np.array([cm.in_collision(q) for q in Q])
    np.testing.assert_array_equal(batch, single)
    assert 0 < batch.sum() < len(Q)  # both outcomes occur
    parts = [bool(cm.colliding_parts(q)) for q in Q[:60]]
    np.testing.assert_array_equal(parts, batch[:60])


def test_fast_fk_agrees_with_pinocchio(model):
    rng = np.random.default_rng(2)
    Q = rng.uniform(xarm6.JOINT_LOWER, xarm6.JOINT_UPPER, size=(50, 6))
    T = frame_poses_batch(Q, model.T_map_armbase, joint_origin_matrices(), model.T_flange_camera)
    for k in range(len(Q)):
        np.testing.assert_allclose(T[k], model.fk_camera(Q[k]), atol=1e-12)


def test_map_obstacle_at_camera_collides_and_far_one_does_not(model):
    cm = CollisionModel()
    p = model.fk_camera(xarm6.HOME_Q)[:3, 3]
    cm.set_obstacles(voxel_block(p, 2), 0.04)
    assert cm.n_obstacles == 125
    assert cm.in_collision(xarm6.HOME_Q)
    assert "map:stereo_camera" in cm.colliding_parts(xarm6.HOME_Q)
    cm.set_obstacles(voxel_block(p + [0.0, -0.5, 0.0], 2), 0.04)
    assert not cm.in_collision(xarm6.HOME_Q)
    cm.clear_obstacles()
    assert cm.n_obstacles == 0 and not cm.in_collision(xarm6.HOME_Q)


def test_margin_option(model):
    """A voxel 2 cm above the stereo camera capsule: free with no margin, colliding with a 3 cm margin."""
    T = model.fk_camera(xarm6.HOME_Q)
    from robot_model.geometry import ARM_CAPSULES

    cap = next(c for c in ARM_CAPSULES if c.name == "stereo_camera")
    T_flange = model.fk_flange(xarm6.HOME_Q)
    mid = T_flange[:3, :3] @ ((np.array(cap.a) + np.array(cap.b)) / 2) + T_flange[:3, 3]
    assert abs(T[2, 1]) > 0.99  # at home the camera y axis is vertical, so "above" is along -y/+y
    v = 0.04
    center = mid + np.array([0.0, 0.0, cap.radius_m + 0.02 + v / 2])
    no_margin = CollisionModel(options=CollisionOptions(margin_m=0.0))
    no_margin.set_obstacles(center[None], v)
    assert not no_margin.in_collision(xarm6.HOME_Q)
    with_margin = CollisionModel(options=CollisionOptions(margin_m=0.03))
    with_margin.set_obstacles(center[None], v)
    assert with_margin.in_collision(xarm6.HOME_Q)


def test_unknown_voxels_are_obstacles_unless_disabled(model):
    p = model.fk_camera(xarm6.HOME_Q)[:3, 3]
    far = voxel_block(p + [0.0, -0.8, 0.0], 1)
    near = voxel_block(p, 1)
    cm = CollisionModel()
    cm.set_obstacles(far, 0.04)
    assert not cm.in_collision(xarm6.HOME_Q)
    cm.set_obstacles(far, 0.04, unknown_centers=near)
    assert cm.in_collision(xarm6.HOME_Q)
    off = CollisionModel(options=CollisionOptions(include_unknown=False))
    off.set_obstacles(far, 0.04, unknown_centers=near)
    assert not off.in_collision(xarm6.HOME_Q)


def test_set_obstacles_rejects_off_grid_centres():
    cm = CollisionModel()
    with pytest.raises(ValueError, match="voxel_centers"):
        cm.set_obstacles(np.array([[0.0, 0.0, 0.0], [0.013, 0.0, 0.0]]), 0.04)
    with pytest.raises(ValueError, match="voxel_size_m"):
        cm.set_obstacles(np.zeros((1, 3)), 0.0)
    with pytest.raises(ValueError, match="margin_m"):
        CollisionOptions(margin_m=-1)


def test_segment_check_finds_obstacle_between_free_ends(model):
    cm = CollisionModel()
    q0 = xarm6.HOME_Q.copy()
    q1 = q0.copy()
    q1[0] += 2.0
    qm = q0.copy()
    qm[0] += 1.0
    cm.set_obstacles(voxel_block(model.fk_camera(qm)[:3, 3], 1), 0.04)
    assert not cm.in_collision(q0) and not cm.in_collision(q1) and cm.in_collision(qm)
    f = cm.segment_first_collision(q0, q1)
    assert f is not None and 0.2 < f < 0.8
    assert not cm.segment_valid(q0, q1)
    q2 = q0.copy()
    q2[0] -= 0.5
    assert cm.segment_valid(q0, q2)


def test_sphere_vs_grid_kernel_matches_brute_force():
    rng = np.random.default_rng(9)
    v = 0.04
    occ = rng.random((8, 7, 6)) < 0.08
    origin = np.array([0.1, -0.2, 0.3])
    centers = origin + np.argwhere(occ) * v
    for _ in range(400):
        p = origin + rng.uniform(-0.05, 0.35, 3)
        R = rng.uniform(0.005, 0.08)
        # brute force: distance from p to each cube [c - v/2, c + v/2]
        d = np.maximum(np.abs(p - centers) - v / 2, 0.0)
        expected = bool(np.any(np.sum(d * d, axis=1) < R * R))
        assert _sphere_hits_grid(p, R, occ, origin, v) == expected


def test_segment_distance_kernel_matches_sampling():
    rng = np.random.default_rng(4)
    s = np.linspace(0, 1, 401)
    for _ in range(100):
        p1, q1, p2, q2 = rng.normal(size=(4, 3))
        A = p1 + s[:, None] * (q1 - p1)
        B = p2 + s[:, None] * (q2 - p2)
        brute = np.min(np.sum((A[:, None] - B[None]) ** 2, axis=-1))
        d2 = _seg_seg_dist2(p1, q1, p2, q2)
        assert d2 <= brute + 1e-12
        assert np.sqrt(brute) - np.sqrt(d2) < 0.01


def test_built_from_robot_model_uses_its_config_and_limits():
    from robot_model.xarm6 import JointLimits

    lim = xarm6.XARM6_LIMITS
    upper = lim.upper.copy()
    upper[0] = 0.1
    narrow = JointLimits(lim.lower, upper, lim.velocity, lim.acceleration, lim.jerk)
    m = RobotModel(RobotConfig(collision=CollisionOptions(margin_m=0.05)), limits=narrow)
    cm = CollisionModel(m)
    assert cm.options.margin_m == 0.05
    assert cm.limits is narrow
    q = xarm6.HOME_Q.copy()
    q[0] = 0.5
    assert not cm.in_collision(q) and not cm.is_valid(q)


def test_camera_outside_workspace_box_is_invalid():
    low_box = RobotConfig(workspace_min_m=(-1.2, -2.0, 0.05), workspace_max_m=(1.2, 0.8, 1.0))
    cm = CollisionModel(low_box)
    assert cm.in_collision(xarm6.HOME_Q)  # home camera at z = 1.42 m
    assert cm.colliding_parts(xarm6.HOME_Q) == ["workspace:camera"]
    assert not CollisionModel(low_box, CollisionOptions(enforce_workspace=False)).in_collision(xarm6.HOME_Q)
