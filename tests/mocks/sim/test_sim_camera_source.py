"""mocks.sim.camera_source: the SIMULATED ImageSource renders what the camera sees at FK(q)."""
from __future__ import annotations

import numpy as np
import pytest

from calib.stereo_model import load_rig_stereo_model
from mocks.sim.benchmark_trees import benchmark_tree
from mocks.sim.camera_source import SimCameraSource, joint_positions, pose_noise_seed
from mocks.sim.renderer import RenderOptions, StereoRenderer


@pytest.fixture(scope="module")
def renderer():
    r = StereoRenderer(benchmark_tree(1), load_rig_stereo_model(), 360, 270, RenderOptions(noise_std_dn=0.0))
    yield r
    r.close()


@pytest.fixture(scope="module")
def robot():
    from robot_model.kinematics import RobotModel

    return RobotModel()


def test_renders_from_forward_kinematics_of_the_joint_state(renderer, robot):
    from drivers.joint_sample import JointSample
    from robot_model.xarm6 import HOME_Q

    src = SimCameraSource(renderer, robot)
    assert "sim" in src.name and src.simulated
    frame = src.render(3, JointSample(stamp_ns=1, position=HOME_Q))
    assert frame.left.shape == frame.right.shape == (270, 360, 3) and frame.left.dtype == np.uint8
    ex = frame.extras
    assert ex["simulated"] is True and ex["capture_index"] == 3 and not ex["joint_state_missing"]
    np.testing.assert_allclose(ex["T_map_leftoptical"], robot.fk_camera(HOME_Q))
    direct = renderer.render(robot.fk_camera(HOME_Q), noise_seed=pose_noise_seed(HOME_Q))
    np.testing.assert_array_equal(frame.left, direct.left)
    np.testing.assert_array_equal(ex["instance_ids"], direct.instance_ids_left)
    np.testing.assert_array_equal(ex["depth"], direct.depth_left)
    assert ex["instance_classes"] == renderer.tree.instance_classes
    # From home the camera looks at the tree 1 m away: wood in view.
    assert np.isfinite(ex["depth"]).mean() > 0.05
    assert src.camera_info_left.width == 360 and src.size == (360, 270)


def test_is_the_capture_engineers_image_source(renderer, robot):
    fake_cameras = pytest.importorskip("mocks.fake_cameras")
    src = SimCameraSource(renderer, robot)
    assert isinstance(src, fake_cameras.ImageSource)
    assert isinstance(src.render(0, np.zeros(6)), fake_cameras.SourceFrame)


def test_any_fk_callable_and_missing_joint_state(renderer):
    from mocks.sim.renderer import look_at

    poses = []

    def fk(q):
        poses.append(q.copy())
        return look_at([0.0, -0.4 - 0.1 * q[0], 1.0], [0.0, -1.0, 1.0])

    src = SimCameraSource(renderer, fk)
    with pytest.raises(ValueError, match="no joint state"):
        src.render(0, None)
    f = src.render(1, [0.5, 0, 0, 0, 0, 0])
    assert f.extras["joint_state_missing"] is False
    with pytest.raises(ValueError, match="no joint state"):   # never the last rendered pose (a busy machine)
        src.render(2, None)
    np.testing.assert_array_equal(f.extras["joint_positions"], [0.5, 0, 0, 0, 0, 0])
    with pytest.raises(ValueError, match="6 finite joint positions"):
        joint_positions([1.0, 2.0])
    with pytest.raises(TypeError, match="fk_camera"):
        SimCameraSource(renderer, 42)
