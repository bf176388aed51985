"""`blightscout calib handeye live` and `calib stereo live` against a drivers node on a real loopback Zenoh
bus: SIMULATED arm, fake trigger board on a pty, fake cameras that render the ChArUco board (SIMULATED) at
FK of the joint state at each trigger. The tool locates the board, drives the arm through its safe pose
set, captures, solves."""
from __future__ import annotations

import tomllib

import numpy as np
import pytest

from calib.board import BoardSpec
from calib.camera_info import load_camera_info
from calib.stereo_model import StereoModel, load_rig_stereo_model
from calib.synthetic import board_facing_camera, charuco_target, render_stereo_scene, scaled_camera_info
from robot_model.config import RobotConfig
from robot_model.kinematics import RobotModel

pytestmark = pytest.mark.slow
SPEC = BoardSpec()


class SyntheticBoardSource:
    """SIMULATED images of a ChArUco board fixed in the map frame, seen from FK(q at the trigger)."""

    name = "synthetic:charuco"

    def __init__(self, robot_model, stereo: StereoModel, T_map_board: np.ndarray):
        self.rm, self.stereo = robot_model, stereo
        self.scene = [(charuco_target(SPEC), T_map_board)]

    def render(self, trigger_seq, joint_state):
        from mocks.fake_cameras import SourceFrame

        q = np.asarray(joint_state.position, dtype=float)
        left, right = render_stereo_scene(self.stereo.left, self.stereo.right, self.stereo.T_left_right,
                                          self.rm.fk_camera(q), self.scene, rng=int(trigger_seq))
        return SourceFrame(np.repeat(left[:, :, None], 3, axis=2), np.repeat(right[:, :, None], 3, axis=2))


def test_live_handeye_through_the_drivers_node(bus_config, tmp_path, capsys):
    from blightscout.cli import main
    from drivers.node import DriversNode
    from drivers.trigger_board import SerialTriggerBoard, TriggerBoardConfig
    from mocks.fake_cameras import FakeStereoCamera
    from mocks.fake_trigger_board import FakeTriggerBoard
    from mocks.sim_arm import SimArmConfig, SimulatedArm
    from robot_model.collision import CollisionModel
    from robot_model.motion import MotionPlanner
    from robot_model.xarm6 import HOME_Q

    rm = RobotModel()  # the configured (default) mount is this SIMULATED rig's truth
    rig = load_rig_stereo_model()
    stereo = StereoModel(scaled_camera_info(rig.left, 720, 540), scaled_camera_info(rig.right, 720, 540))
    home = np.asarray(HOME_Q, dtype=float)
    T_map_board = board_facing_camera(rm.fk_camera(home), SPEC, 0.5)
    with FakeTriggerBoard() as fake:
        board = SerialTriggerBoard(TriggerBoardConfig(port=fake.port, open_settle_s=0.0, value_delay_s=0.01))
        camera = FakeStereoCamera(fake, SyntheticBoardSource(rm, stereo, T_map_board))
        arm = SimulatedArm(SimArmConfig(time_scale=0.0, initial_q_rad=tuple(home)))
        planner = MotionPlanner(rm, CollisionModel(rm), RobotConfig().motion)
        node = DriversNode(bus_config, arm, board, camera, stereo_model=stereo, role="hub", plan_fn=planner.plan)
        thread = node.run_in_thread()
        try:
            assert node.ready.wait(20) and not node.error, node.error
            out = tmp_path / "mount.toml"
            live_flags = ["--set", f'bus.hub="{bus_config.hub}"', "--set", f'bus.robot="{bus_config.robot}"',
                          "--set", 'drivers.cameras="sim"', "--set", 'drivers.arm="simulated"']
            rc = main(["calib", "handeye", "live", "--out", str(out), *live_flags])
            text = capsys.readouterr()
            assert rc == 0, text.err
            q_end = np.asarray(arm.read_state().q)
            calib_dir = tmp_path / "stereo"
            rc = main(["calib", "stereo", "live", "--out", str(calib_dir), *live_flags])
            stereo_text = capsys.readouterr()
            assert rc == 0, stereo_text.err
        finally:
            node.stop()
            thread.join(20)
    assert "pose 12/12 captured" in text.out
    robot = tomllib.loads(out.read_text())["robot"]
    d = np.linalg.inv(RobotConfig().T_flange_camera) @ RobotConfig(**robot).T_flange_camera
    assert np.linalg.norm(d[:3, 3]) < 2e-3, text.out
    assert np.degrees(np.arccos(np.clip((np.trace(d[:3, :3]) - 1) / 2, -1, 1))) < 0.2
    saved = sorted(p.name for p in (tmp_path / "mount_captures").iterdir())
    assert "left_start.png" in saved and "joints.yaml" in saved and len(saved) == 2 * 13 + 1
    assert np.max(np.abs(q_end - home)) < 1e-3  # back at the start pose
    assert "REFINED" in text.out and "<- best" in text.out
    # stereo live: the arm moved the rig around the fixed board; the rig's (scaled) calibration comes back
    est = load_camera_info(calib_dir / "firefly_left.yaml")
    assert est.K[0, 0] == pytest.approx(stereo.left.K[0, 0], abs=2.0)
    assert est.K[0, 2] == pytest.approx(stereo.left.K[0, 2], abs=2.0)
    assert StereoModel(est, load_camera_info(calib_dir / "firefly_right.yaml")).baseline_m == pytest.approx(
        stereo.baseline_m, abs=5e-4)
    assert "pose 15/15 captured" in stereo_text.out and (calib_dir / "captures" / "joints.yaml").is_file()
