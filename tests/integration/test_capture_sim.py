"""A SIMULATED capture end to end: fake board (pty) -> fake cameras rendering the sim tree at FK(q at the
trigger) -> CameraService -> Zenoh -> client. The published capture carries the renderer's images, its
ground truth (instance ids, classes, depth) and the calibration at the rendered resolution."""
from __future__ import annotations

import queue
import time

import numpy as np
import pytest

from bus import topics
from bus.stereo import subscribe_captures
from bus.convert import msg_to_image
from bus.messages import CaptureRequest
from bus.node import BusTimeout, Node
from calib.camera_info import RIG_LEFT, RIG_RIGHT, load_camera_info
from calib.stereo_model import StereoModel, load_rig_stereo_model
from drivers.camera_service import CameraService, CameraServiceOptions
from drivers.joint_sample import JointSample
from drivers.trigger_board import SerialTriggerBoard, TriggerBoardConfig
from mocks.fake_cameras import FakeStereoCamera
from mocks.fake_trigger_board import FakeTriggerBoard

W, H = 360, 270

pytestmark = pytest.mark.slow


def test_simulated_capture_on_the_bus(bus_config):
    from mocks.sim.benchmark_trees import benchmark_tree
    from mocks.sim.camera_source import SimCameraSource, pose_noise_seed
    from mocks.sim.renderer import RenderOptions, StereoRenderer, scaled_camera_info
    from robot_model.kinematics import RobotModel
    from robot_model.xarm6 import HOME_Q

    robot = RobotModel()
    q_home = np.asarray(HOME_Q, dtype=float)

    def joint_state(stamp_ns: int) -> JointSample:
        return JointSample(stamp_ns, q_home, np.zeros(6))

    model = StereoModel(scaled_camera_info(load_camera_info(RIG_LEFT), W, H),
                        scaled_camera_info(load_camera_info(RIG_RIGHT), W, H))
    with StereoRenderer(benchmark_tree(1), load_rig_stereo_model(), W, H, RenderOptions(noise_std_dn=0.0)) as renderer, \
            FakeTriggerBoard() as fake:
        renderer.warm_up()  # as the app does: the first capture does not wait for numba to compile
        board = SerialTriggerBoard(TriggerBoardConfig(port=fake.port, open_settle_s=0.0, value_delay_s=0.01))
        cam = FakeStereoCamera(fake, SimCameraSource(renderer, robot))
        drivers = Node("drivers", bus_config, role="hub").open()   # the hub first: members fail fast without it
        client = Node("client", bus_config)
        svc = CameraService(board, cam, drivers, joint_state, calibration=model,
                            options=CameraServiceOptions(capture_timeout_s=30.0, calibration_period_s=0.5))
        try:
            stereo, cals = queue.Queue(), queue.Queue()
            subscribe_captures(client, stereo.put)            # pairing + both images
            client.subscribe(topics.CAMERA_LEFT_INFO, cals.put)
            svc.start()
            # generous bounds, not timing goals: the pair is rendered on this (possibly busy) machine's CPU
            deadline = time.monotonic() + 120
            msg, replies = None, []
            # Camera images are published "drop under congestion" (bus/node.py): on a machine whose cores are
            # busy a pair can be lost on the way, and the pipeline then asks again (InspectionLoop.capture).
            # So does this test: up to three captures, each acknowledged, until one arrives whole.
            while msg is None and len(replies) < 3:
                try:
                    reply = client.request(topics.CAMERA_CAPTURE, CaptureRequest(request_id=f"sim{len(replies)}"),
                                           timeout_s=40.0)
                except BusTimeout:
                    assert time.monotonic() < deadline, "camera service never answered"
                    continue
                assert reply.ok, reply.message
                replies.append(reply)
                end = time.monotonic() + 30
                while time.monotonic() < end:
                    try:
                        m = stereo.get(timeout=0.2)
                    except queue.Empty:
                        continue
                    if m.capture_id == reply.capture_id:
                        msg = m
                        break
            assert msg is not None, f"none of {len(replies)} acknowledged captures arrived"
            cal = cals.get(timeout=30)
        finally:
            svc.stop()
            client.close()
            drivers.close()
            board.disconnect()
            cam.disconnect()

        assert msg.simulated and msg.source.startswith("fake:sim:")
        # Exactly what the renderer sees from FK(q at the trigger), with the pose's noise seed.
        direct = renderer.render(robot.fk_camera(q_home), noise_seed=pose_noise_seed(q_home))
        np.testing.assert_array_equal(msg_to_image(msg.left), direct.left)
        np.testing.assert_array_equal(msg_to_image(msg.right), direct.right)
        t = msg.sim_truth
        ids = np.frombuffer(t.instance_ids, "<i4").reshape(t.height, t.width)
        np.testing.assert_array_equal(ids, direct.instance_ids_left)
        depth = np.frombuffer(t.depth, "<f4").reshape(t.height, t.width)
        np.testing.assert_array_equal(depth, direct.depth_left)
        assert dict(t.instance_class) == {int(k): int(v) for k, v in direct.instances.items()}
        np.testing.assert_allclose(msg.joint_state.position, q_home)
        assert (cal.width, cal.height) == (W, H)
