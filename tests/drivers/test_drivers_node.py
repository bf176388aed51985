"""The drivers node's transforms agree with the robot model's forward kinematics."""
from __future__ import annotations

import numpy as np

from bus.convert import quaternion_to_rotation
from bus.session import BusConfig
from drivers.node import DriversNode
from robot_model.kinematics import RobotModel
from robot_model.xarm6 import HOME_Q


def _T(tf):
    T = np.eye(4)
    T[:3, :3] = quaternion_to_rotation((tf.rotation.x, tf.rotation.y, tf.rotation.z, tf.rotation.w))
    T[:3, 3] = (tf.translation.x, tf.translation.y, tf.translation.z)
    return T


def test_tf_chain_composes_to_the_camera_pose():
    rm = RobotModel()
    node = DriversNode(BusConfig(), arm=None, board=None, camera=None, robot_model=rm)
    q = np.asarray(HOME_Q) + np.array([0.1, -0.2, 0.3, 0.1, -0.1, 0.2])
    msg = node.transforms(q, 5)
    names = [(t.parent_frame_id, t.child_frame_id) for t in msg.transforms]
    assert names == [("map", "arm_base"), ("arm_base", "flange"), ("flange", "firefly_left"),
                     ("firefly_left", "firefly_right")]
    Ts = [_T(t) for t in msg.transforms]
    np.testing.assert_allclose(Ts[0] @ Ts[1] @ Ts[2], rm.fk_camera(q), atol=1e-9)
    np.testing.assert_allclose(Ts[0] @ Ts[1] @ Ts[2] @ Ts[3], rm.fk_camera_right(q), atol=1e-9)
    np.testing.assert_allclose(Ts[0][:3, 3], [0, -0.095, 0.70628], atol=1e-6)
