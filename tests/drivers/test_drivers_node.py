"""The drivers node's transforms (tf + tf_static) agree with the robot model's forward kinematics, and the
left-to-right camera transform comes from the stereo calibration."""
from __future__ import annotations

import numpy as np
import pytest

from bus.convert import quaternion_to_rotation
from bus.session import BusConfig
from calib.stereo_model import load_rig_stereo_model
from drivers.node import DriversNode
from robot_model.kinematics import RobotModel
from robot_model.xarm6 import HOME_Q


def _T(tf):
    T = np.eye(4)
    T[:3, :3] = quaternion_to_rotation((tf.rotation.x, tf.rotation.y, tf.rotation.z, tf.rotation.w))
    T[:3, 3] = (tf.translation.x, tf.translation.y, tf.translation.z)
    return T


def _tree(*msgs):
    return {t.child_frame_id: (t.parent_frame_id, _T(t)) for msg in msgs for t in msg.transforms}


def _pose(tree, frame):
    T = np.eye(4)
    while frame in tree:
        parent, Tpc = tree[frame]
        T = Tpc @ T
        frame = parent
    assert frame == "map"
    return T


def test_tf_tree_composes_to_the_robot_model_poses():
    rm = RobotModel()
    node = DriversNode(BusConfig(), arm=None, board=None, camera=None, robot_model=rm)
    q = np.asarray(HOME_Q) + np.array([0.1, -0.2, 0.3, 0.1, -0.1, 0.2])
    dynamic, static = node.transforms(q, 5), node.static_transforms(5)
    assert [(t.parent_frame_id, t.child_frame_id) for t in dynamic.transforms] == [
        ("link_base", "link1"), ("link1", "link2"), ("link2", "link3"), ("link3", "link4"), ("link4", "link5"),
        ("link5", "link6")]
    assert [(t.parent_frame_id, t.child_frame_id) for t in static.transforms] == [
        ("map", "base_footprint"), ("base_footprint", "link_base"), ("link6", "camera_left_optical_frame"),
        ("camera_left_optical_frame", "camera_right_optical_frame")]
    tree = _tree(dynamic, static)
    np.testing.assert_allclose(_pose(tree, "camera_left_optical_frame"), rm.fk_camera(q), atol=1e-9)
    np.testing.assert_allclose(_pose(tree, "link6"), rm.fk_flange(q), atol=1e-9)
    np.testing.assert_allclose(_pose(tree, "link_base")[:3, 3], [0, -0.095, 0.70628], atol=1e-6)
    # no stereo calibration: the robot description's nominal right camera
    np.testing.assert_allclose(_pose(tree, "camera_right_optical_frame"), rm.fk_camera_right(q), atol=1e-9)


def test_left_to_right_transform_comes_from_the_stereo_calibration():
    sm = load_rig_stereo_model()
    node = DriversNode(BusConfig(), arm=None, board=None, camera=None, robot_model=RobotModel(), stereo_model=sm)
    tf = [t for t in node.static_transforms(5).transforms if t.child_frame_id == "camera_right_optical_frame"][0]
    np.testing.assert_allclose(_T(tf), sm.T_left_right, atol=1e-6)
    assert abs(np.linalg.norm(_T(tf)[:3, 3]) - 0.06) > 1e-4        # the calibrated baseline, not the nominal 60 mm


def test_with_a_base_map_odom_base_link_and_the_arm_are_one_tree():
    """The row's tf with a base: map -> odom (the re-localization's correction, pipeline.row.frame.map_odom) ->
    base_link (odometry) -> base_footprint -> ... -> camera composes, at the stop, to the camera pose the
    inspection used (its map is the stop's footprint: rm.fk_camera(q)); after the base drove on, to where the
    corrected odometry puts it."""
    from types import SimpleNamespace

    from drivers.base import BasePose
    from pipeline.row.frame import Pose2, map_odom, odom_correction

    rm = RobotModel()
    odom = [BasePose(2.31, 0.07, 0.05, stamp_ns=5)]                   # odometry, drifted
    base = SimpleNamespace(state=lambda: SimpleNamespace(pose=odom[0]))
    node = DriversNode(BusConfig(), arm=None, board=None, camera=None, robot_model=rm, base=base)
    assert node.base_transforms() is not None and np.allclose(node.map_odom[2], -0.05)  # map: where it started
    localized = Pose2(2.2, -0.01, 0.01)                                # row<-footprint, from the trunk marker
    row_odom = odom_correction(localized, Pose2(odom[0].x, odom[0].y, odom[0].yaw))
    mo = map_odom(localized, row_odom)
    node.set_map_odom(mo.x, mo.y, mo.yaw)
    q = np.asarray(HOME_Q) + np.array([0.1, -0.2, 0.3, 0.1, -0.1, 0.2])
    static = node.static_transforms(5)
    assert ("base_link", "base_footprint") in [(t.parent_frame_id, t.child_frame_id) for t in static.transforms]
    assert "map" not in [t.parent_frame_id for t in static.transforms]   # base_footprint has one parent
    base_tf = node.base_transforms()
    assert [(t.parent_frame_id, t.child_frame_id) for t in base_tf.transforms] == [("map", "odom"),
                                                                                 ("odom", "base_link")]
    tree = _tree(node.transforms(q, 5), static, base_tf)
    np.testing.assert_allclose(_pose(tree, "camera_left_optical_frame"), rm.fk_camera(q), atol=1e-9)
    np.testing.assert_allclose(_pose(tree, "camera_right_optical_frame"), rm.fk_camera_right(q), atol=1e-9)
    # the base drives 0.5 m on: the chain follows the corrected odometry, in the stop's map frame
    odom[0] = BasePose(2.31 + 0.5 * np.cos(0.05), 0.07 + 0.5 * np.sin(0.05), 0.05, stamp_ns=6)
    tree = _tree(node.transforms(q, 6), static, node.base_transforms())
    moved = localized.inverse() @ row_odom @ Pose2(odom[0].x, odom[0].y, odom[0].yaw)
    assert moved.x == pytest.approx(0.5, abs=1e-9) and abs(moved.y) < 1e-9
    np.testing.assert_allclose(_pose(tree, "camera_left_optical_frame"), moved.matrix() @ rm.fk_camera(q), atol=1e-9)
