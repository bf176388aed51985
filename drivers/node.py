"""The drivers node: the arm, the trigger board and the stereo camera on the bus.

It composes the two device services — `ArmService` (joint state at 100 Hz, status, faults; serves arm/goal,
arm/stop, arm/recover) and `CameraService` (serves camera/capture; publishes camera/stereo with the joint
state sampled at each trigger, calibration, device status) — over one node and one Zenoh session. The
devices may be real (xArm SDK, serial board, GenTL cameras) or fake at the protocol level; this node cannot
tell, and neither can the pipeline on the other side of the bus.

Shutdown order (stop event, SIGINT/SIGTERM in a node process): triggering stops, the arm is stopped and
held, then every device is disconnected.
"""
from __future__ import annotations

import logging
import threading
import time
from typing import Any

import numpy as np

from bus import messages as m
from bus import topics
from bus.convert import rotation_to_quaternion
from bus.node import Node
from bus.session import BusConfig
from drivers.arm_service import ArmService, ArmServiceConfig
from drivers.camera_service import CameraService, CameraServiceOptions
from drivers.joint_sample import JointStateHistory

log = logging.getLogger(__name__)


class DriversNode(Node):
    """Serves `arm`, `board` and `camera` on the bus. `ready` is set once everything is up, or on failure
    with `error` saying what did not start."""

    def __init__(self, bus: BusConfig, arm: Any, board: Any, camera: Any, stereo_model: Any = None,
                 role: str = "hub", description: str = "", arm_service: ArmServiceConfig | None = None,
                 camera_service: CameraServiceOptions | None = None, name: str = "drivers", plan_fn: Any = None,
                 robot_model: Any = None, tf_rate_hz: float = 10.0):
        super().__init__(name, bus, role)
        self.arm, self.board, self.camera = arm, board, camera
        self.stereo_model = stereo_model
        self.description = description
        self.arm_service_config = arm_service
        self.camera_service_options = camera_service
        self.plan_fn = plan_fn  # joint-target goals: (q0, q1) -> TimedTrajectory, collision-checked
        self.robot_model = robot_model  # for the tf topic (None: no transforms published)
        self.tf_rate_hz = tf_rate_hz
        self.arm_service: ArmService | None = None
        self.camera_service: CameraService | None = None
        self.ready = threading.Event()
        self.error = ""
        self._connected: list[Any] = []

    def setup(self) -> None:
        try:
            self.arm.connect()
            self._connected.append(self.arm)
            # the joint state at each trigger comes straight from the arm samples (not back over the bus, whose
            # reader thread can lag on a busy host and would stamp a capture with where the arm was)
            history = JointStateHistory()
            self.arm_service = ArmService(
                self.arm, self, self.arm_service_config, plan_fn=self.plan_fn,
                on_state=lambda st: history.add_values(int(st.stamp_ns), st.q, st.dq)).start()
            self.camera_service = CameraService(self.board, self.camera, self, history,
                                                calibration=self.stereo_model,
                                                options=self.camera_service_options)
            self.camera_service.start()
            self._connected += [self.camera, self.board]
            log.info("drivers node up: %s", self.description)
            if self.robot_model is not None:
                self._tf_pub = self.publisher(topics.TF)
                threading.Thread(target=self._tf_loop, name="drivers-tf", daemon=True).start()
        except Exception as e:
            self.error = f"{type(e).__name__}: {e}"
            raise
        finally:
            self.ready.set()

    def transforms(self, q: np.ndarray, stamp_ns: int) -> m.FrameTransforms:
        """map -> arm_base -> flange -> firefly_left -> firefly_right at joint state q (rad), as Foxglove
        FrameTransforms (so recordings show the arm and camera in Foxglove and in Rerun's MCAP loader)."""
        rm = self.robot_model
        T_map_flange = rm.fk_flange(q)
        T_base_flange = rm.fk_flange(q, frame="arm_base")
        T_map_left, T_map_right = rm.fk_camera(q), rm.fk_camera_right(q)
        chain = (("map", "arm_base", T_map_flange @ np.linalg.inv(T_base_flange)),
                 ("arm_base", "flange", T_base_flange),
                 ("flange", "firefly_left", np.linalg.inv(T_map_flange) @ T_map_left),
                 ("firefly_left", "firefly_right", np.linalg.inv(T_map_left) @ T_map_right))
        msg = m.FrameTransforms()
        for parent, child, T in chain:
            tf = msg.transforms.add(parent_frame_id=parent, child_frame_id=child)
            tf.timestamp.FromNanoseconds(int(stamp_ns))
            tf.translation.x, tf.translation.y, tf.translation.z = (float(v) for v in T[:3, 3])
            x, y, z, w = rotation_to_quaternion(T[:3, :3])
            tf.rotation.x, tf.rotation.y, tf.rotation.z, tf.rotation.w = x, y, z, w
        return msg

    def _tf_loop(self) -> None:
        period = 1.0 / self.tf_rate_hz
        while not self.stop_event.wait(period):
            try:
                st = self.arm.read_state()
                self._tf_pub.put(self.transforms(np.asarray(st.q, dtype=float), st.stamp_ns or time.time_ns()))
            except Exception:  # noqa: BLE001 - a missed transform is not worth stopping the node for
                log.debug("tf: no arm state", exc_info=True)

    def teardown(self) -> None:
        if self.camera_service is not None:
            try:
                self.camera_service.stop()
            except Exception:  # noqa: BLE001 - shutting down: keep going
                log.exception("stopping the camera service")
        try:
            self.arm.stop()
        except Exception:  # noqa: BLE001
            log.exception("stopping the arm")
        if self.arm_service is not None:
            self.arm_service.close()
        for dev in reversed(self._connected):
            try:
                dev.disconnect()
            except Exception:  # noqa: BLE001
                log.exception("disconnecting %r", dev)
