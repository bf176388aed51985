"""pinocchio model from the generated URDF vs UFACTORY's modified-DH table; DLS IK for camera poses."""
from __future__ import annotations

import numpy as np
import pytest

from robot_model import xarm6
from robot_model.config import IKOptions, RobotConfig
from robot_model.kinematics import RobotModel, camera_roll_deg
from robot_model.urdf import CAMERA_LEFT_FRAME, build_urdf
from robot_model.xarm6 import JointLimits


@pytest.fixture(scope="module")
def model():
    return RobotModel()


def test_urdf_is_generated_from_config():
    cfg = RobotConfig(base_mount_xyz_m=(0.1, 0.2, 0.3))
    urdf = build_urdf(cfg)
    assert '<joint name="arm_base_mount" type="fixed">' in urdf
    assert 'xyz="0.1 0.2 0.3"' in urdf
    assert CAMERA_LEFT_FRAME in urdf
    assert urdf.count('type="revolute"') == 6


def test_fk_zero_is_known_flange_pose(model):
    T = model.fk_flange(np.zeros(6), frame="arm_base")
    np.testing.assert_allclose(T[:3, 3], [0.207, 0.0, 0.112], atol=1e-12)
    np.testing.assert_allclose(T[:3, :3], np.diag([1.0, -1.0, -1.0]), atol=1e-12)


def test_fk_agrees_with_ufactory_mdh_table(model):
    rng = np.random.default_rng(3)
    for _ in range(300):
        q = rng.uniform(xarm6.JOINT_LOWER, xarm6.JOINT_UPPER)
        np.testing.assert_allclose(model.fk_flange(q, frame="arm_base"), xarm6.mdh_fk(q), atol=1e-12)


def test_home_pose_matches_paper_robot(model):
    # UPSTREAM §5.4: home EE at (0, -0.371, 1.366); left optical at (0.030, -0.487, 1.421) looking along -y
    np.testing.assert_allclose(model.fk_flange(xarm6.HOME_Q)[:3, 3], [0.0, -0.371, 1.366], atol=1e-3)
    Tc = model.fk_camera(xarm6.HOME_Q)
    np.testing.assert_allclose(Tc[:3, 3], [0.030, -0.487, 1.421], atol=1e-3)
    np.testing.assert_allclose(Tc[:3, 2], [0.0, -1.0, 0.0], atol=1e-9)
    # right camera 6 cm along the left optical x axis
    np.testing.assert_allclose(model.fk_camera_right(xarm6.HOME_Q)[:3, 3] - Tc[:3, 3], 0.06 * Tc[:3, 0], atol=1e-12)
    np.testing.assert_allclose(model.flange_pose_for_camera(Tc), model.fk_flange(xarm6.HOME_Q), atol=1e-12)


def test_camera_jacobian_matches_finite_differences(model):
    q = xarm6.HOME_Q + 0.1
    J = model.camera_jacobian(q)
    eps = 1e-6
    for i in range(6):
        dq = np.zeros(6)
        dq[i] = eps
        dp = (model.fk_camera(q + dq)[:3, 3] - model.fk_camera(q - dq)[:3, 3]) / (2 * eps)
        np.testing.assert_allclose(J[:3, i], dp, atol=1e-6)


def test_ik_position_and_axis_from_random_reachable_targets(model):
    rng = np.random.default_rng(7)
    solved = 0
    for _ in range(25):
        q_true = rng.uniform(xarm6.JOINT_LOWER, xarm6.JOINT_UPPER)
        T = model.fk_camera(q_true)
        q = model.ik_camera(T[:3, 3], T[:3, 2])
        if q is None:
            continue
        solved += 1
        Tq = model.fk_camera(q)
        assert np.linalg.norm(Tq[:3, 3] - T[:3, 3]) < 1e-3
        assert np.degrees(np.arccos(np.clip(Tq[:3, 2] @ T[:3, 2], -1, 1))) < 0.5
        assert model.limits.within(q)
    assert solved >= 23


def test_ik_with_4x4_target_and_seed(model):
    T = model.fk_camera(xarm6.HOME_Q + np.array([0.2, 0.1, -0.1, 0.0, 0.2, 0.0]))
    q = model.ik_camera(T, seeds=xarm6.HOME_Q)
    assert q is not None
    np.testing.assert_allclose(model.fk_camera(q)[:3, 3], T[:3, 3], atol=1e-3)


def test_ik_respects_narrowed_joint_limits():
    lim = xarm6.XARM6_LIMITS
    lower = lim.lower.copy()
    upper = lim.upper.copy()
    lower[0], upper[0] = -0.5, 0.5  # joint1 only +-0.5 rad
    lower[3], upper[3] = -1.0, 1.0
    narrow = JointLimits(lower, upper, lim.velocity, lim.acceleration, lim.jerk)
    m = RobotModel(limits=narrow)
    rng = np.random.default_rng(11)
    n = 0
    for _ in range(10):
        q_true = rng.uniform(lower, upper)
        T = m.fk_camera(q_true)
        q = m.ik_camera(T[:3, 3], T[:3, 2])
        if q is not None:
            n += 1
            assert narrow.within(q)
            np.testing.assert_allclose(m.fk_camera(q)[:3, 3], T[:3, 3], atol=1e-3)
    assert n >= 8
    # with the shoulder and elbow boxed in too, a target behind the robot (joint1 = pi) is out of reach
    lower[1], upper[1], lower[2], upper[2] = -0.2, 0.2, -1.0, -0.6
    boxed = RobotModel(limits=JointLimits(lower, upper, lim.velocity, lim.acceleration, lim.jerk))
    T = m.fk_camera(np.array([np.pi, 0.0, -0.8, 0.0, 0.0, 0.0]))
    assert boxed.ik_camera(T[:3, 3], T[:3, 2]) is None


def test_ik_unreachable_and_outside_workspace_give_none(model):
    assert model.ik_camera([0.0, -2.5, 1.0], [0.0, -1.0, 0.0]) is None  # 2.4 m from the arm, in the box? no
    cfg = RobotConfig(workspace_min_m=(-1, -1, 0.05), workspace_max_m=(1, 1, 1.0))
    m = RobotModel(cfg)
    T = m.fk_camera(xarm6.HOME_Q)  # z = 1.42 > 1.0
    assert m.ik_camera(T) is None
    assert model.ik_camera(T) is not None


def test_ik_accept_callback_moves_to_next_solution(model):
    T = model.fk_camera(xarm6.HOME_Q)
    first = model.ik_camera(T[:3, 3], T[:3, 2])
    rejected = []

    def accept(q):
        if not rejected:
            rejected.append(q)
            return False
        return True

    second = model.ik_camera(T[:3, 3], T[:3, 2], accept=accept)
    assert second is not None and rejected
    assert np.max(np.abs(second - rejected[0])) > 1e-3
    assert np.linalg.norm(model.fk_camera(second)[:3, 3] - T[:3, 3]) < 1e-3
    assert first is not None
    sols = model.ik_camera_solutions(T[:3, 3], T[:3, 2], max_solutions=3)
    assert len(sols) == 3


def test_roll_constrained_ik_is_upright():
    m = RobotModel(RobotConfig(camera_roll_tolerance_deg=5.0))
    free = RobotModel()
    axis = np.array([0.3, -1.0, -0.2])
    axis /= np.linalg.norm(axis)
    p = np.array([0.1, -0.55, 1.2])
    q = m.ik_camera(p, axis)
    assert q is not None
    T = m.fk_camera(q)
    assert camera_roll_deg(T[:3, :3]) < 1.0
    assert T[:3, 2] @ axis > np.cos(np.radians(0.5))
    assert free.ik_camera(p, axis) is not None


def test_config_validation_messages():
    with pytest.raises(ValueError, match="workspace_min_m"):
        RobotConfig(workspace_min_m=(0, 0, 0), workspace_max_m=(0, 1, 1))
    with pytest.raises(ValueError, match="base_mount_xyz_m"):
        RobotConfig(base_mount_xyz_m=(0, 1))
    with pytest.raises(ValueError, match="damping"):
        IKOptions(damping=0)
    with pytest.raises(ValueError, match="camera_roll_tolerance_deg"):
        RobotConfig(camera_roll_tolerance_deg=200)
    assert RobotConfig(ik={"max_iterations": 5}).ik.max_iterations == 5


def test_nested_option_tables_from_dicts():
    cfg = RobotConfig(ik={"max_iterations": 50}, collision={"margin_m": 0.02}, motion={"velocity_scale": 0.5})
    assert cfg.ik.max_iterations == 50 and cfg.collision.margin_m == 0.02 and cfg.motion.velocity_scale == 0.5
    with pytest.raises(ValueError, match="velocity_scale"):
        RobotConfig(motion={"velocity_scale": 5.0})


def test_committed_urdf_is_current():
    """The committed URDF means what a fresh generation means (numbers within 1e-8 relative, 1e-9 absolute:
    a CPU's last-bit differences do not make it stale; a changed mount, link or limit does)."""
    from robot_model.urdf import DEFAULT_URDF_PATH
    from tests.semantic_compare import xml_differences

    diffs = xml_differences(DEFAULT_URDF_PATH.read_text(encoding="utf-8"), build_urdf(RobotConfig()))
    assert diffs == [], (f"{DEFAULT_URDF_PATH} is stale: regenerate it with `python -m robot_model.urdf`\n"
                         + "\n".join(diffs[:10]))


def test_semantic_urdf_comparison_catches_a_changed_mount():
    """The staleness check can fail: a moved camera mount and a removed link are differences."""
    from tests.semantic_compare import xml_differences

    ref = build_urdf(RobotConfig())
    moved = build_urdf(RobotConfig(camera_mount_xyz_m=(0.0, -0.0425, 0.041)))
    assert any("camera_left_optical_frame_joint" in d for d in xml_differences(ref, moved))
    fewer = ref.replace('  <link name="camera_right_optical_frame"/>\n', "")
    assert xml_differences(ref, fewer)


def test_urdf_numbers_do_not_carry_cpu_round_off():
    """Values that differ only in their last bits on two CPUs (the issue's two cases) print the same, and
    -0 and 1e-17 noise print as 0: the written URDF is the same file on every machine."""
    from robot_model.urdf import URDF_DIGITS, _num

    assert _num(0.3947911196997614, URDF_DIGITS) == _num(0.39479111969976194, URDF_DIGITS) == "0.39479112"
    assert _num(0.06500000000000002, URDF_DIGITS) == _num(0.065, URDF_DIGITS) == "0.065"
    assert _num(-0.0, URDF_DIGITS) == _num(1e-17, URDF_DIGITS) == _num(-3e-16, URDF_DIGITS) == "0"
    assert _num(-1.5707963267948966, URDF_DIGITS) == "-1.57079633"
    assert _num(0.1 + 0.2, None) == repr(0.1 + 0.2)  # the kinematic model keeps exact floats


def test_committed_urdf_gives_the_models_kinematics():
    """The 9-digit committed file, loaded by pinocchio, has the exact model's FK to well below a micrometre."""
    import pinocchio as pin

    from robot_model.urdf import DEFAULT_URDF_PATH

    exact = RobotModel()
    committed = pin.buildModelFromXML(DEFAULT_URDF_PATH.read_text(encoding="utf-8"))
    data = committed.createData()
    fid = committed.getFrameId(CAMERA_LEFT_FRAME)
    rng = np.random.default_rng(3)
    for _ in range(20):
        q = rng.uniform(-2.0, 2.0, 6)
        pin.framesForwardKinematics(committed, data, q)
        np.testing.assert_allclose(data.oMf[fid].homogeneous, exact.fk_camera(q), atol=1e-7)


def test_compiled_log3_matches_pinocchio():
    import pinocchio as pin

    from robot_model.dls_ik import _log3

    rng = np.random.default_rng(8)
    for _ in range(200):
        w = rng.normal(size=3)
        w *= rng.uniform(0, np.pi - 1e-3) / np.linalg.norm(w)
        R = pin.exp3(w)
        np.testing.assert_allclose(_log3(R), pin.log3(R), atol=1e-7)
    R = pin.exp3(np.array([0.0, 0.0, np.pi]))
    np.testing.assert_allclose(np.abs(_log3(R)), [0, 0, np.pi], atol=1e-6)


def test_targets_beyond_the_arm_reach_are_rejected_early(model):
    assert 0.85 < model.max_reach_m < 0.95
    far = np.array([0.0, -0.095 - 1.0, 0.973])  # 1.0 m in front of the shoulder
    assert model.ik_camera_solutions(far, [0.0, -1.0, 0.0]) == []
