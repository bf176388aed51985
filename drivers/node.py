"""The drivers node: the arm, the trigger board and the stereo camera on the bus.

It composes the two device services — `ArmService` (joint state at 100 Hz, status, faults; serves arm/goal,
arm/stop, arm/recover) and `CameraService` (serves camera/capture; publishes camera/stereo with the joint
state sampled at each trigger, calibration, device status) — and the tf tree (`tf`: the arm's joints at 10 Hz;
`tf_static`, latched: mount, hand-eye and the calibrated left-to-right camera transform) over one node and one Zenoh session. The
devices may be real (xArm SDK, serial board, GenTL cameras) or fake at the protocol level; this node cannot
tell, and neither can the pipeline on the other side of the bus.

With a mobile base (`base`, a drivers.base.Base), the arm and the base pass through one interlock
(drivers/interlock.py): the base drives only with the arm stowed and still, the arm moves only with the base at
rest, and a fault of either (an e-stop, stale odometry) stops both. `self.base` is then the interlocked base:
whatever drives it through this node (a row loop) passes the same gate as the arm's goals.

The tf tree with a base is one tree, as RViz wants it (REP 105): `map -> odom -> base_link -> base_footprint ->
link_base -> link1 ... link6 -> camera_left_optical_frame -> camera_right_optical_frame`. `odom -> base_link`
is the base's odometry pose, `map -> odom` the correction `set_map_odom` sets (the row sets it at each
re-localization: blightscout/row.py; until then the map frame is the footprint where the base stood when the
node started), both on `tf` at the tf rate; `base_link -> base_footprint` (identity: the footprint is the
base's own frame on the ground, the robot description's root) is static. Without a base the map frame is the
fixed footprint (`map -> base_footprint`, static), as in the paper.

Shutdown order (stop event, SIGINT/SIGTERM in a node process): motion first (the base, then the arm is
stopped), then triggering stops, then every device is disconnected.
"""
from __future__ import annotations

import logging
import math
import threading
import time
from typing import Any

import numpy as np

from bus import messages as m
from bus import topics
from bus.convert import rotation_to_quaternion
from bus.latched import latched_publisher
from bus.node import Node
from bus.session import BusConfig
from drivers.arm_service import ArmService, ArmServiceConfig
from drivers.base import BaseConfig
from drivers.camera_service import CameraService, CameraServiceOptions
from drivers.interlock import Interlock, InterlockedArm, InterlockedBase
from drivers.joint_sample import JointStateHistory
from robot_model import xarm6
from robot_model.urdf import ARM_BASE_LINK, CAMERA_LEFT_FRAME, CAMERA_RIGHT_FRAME, ROOT_LINK

log = logging.getLogger(__name__)


class DriversNode(Node):
    """Serves `arm`, `board` and `camera` on the bus. `ready` is set once everything is up, or on failure
    with `error` saying what did not start."""

    def __init__(self, bus: BusConfig, arm: Any, board: Any, camera: Any, stereo_model: Any = None,
                 role: str = "hub", description: str = "", arm_service: ArmServiceConfig | None = None,
                 camera_service: CameraServiceOptions | None = None, name: str = "drivers", plan_fn: Any = None,
                 robot_model: Any = None, tf_rate_hz: float = 10.0, tf_static_period_s: float = 5.0,
                 base: Any = None, base_config: BaseConfig | None = None):
        super().__init__(name, bus, role)
        self.base_device = base                   # the base as given (None: a fixed base, no interlock)
        self.base: Any = None                     # the interlocked base, once set up
        self.base_config = base_config or BaseConfig()
        self.interlock: Interlock | None = None
        self.map_odom: tuple[float, float, float] | None = None   # planar map<-odom (x m, y m, yaw rad)
        self.arm, self.board, self.camera = arm, board, camera
        self.stereo_model = stereo_model
        self.description = description
        self.arm_service_config = arm_service
        self.camera_service_options = camera_service
        self.plan_fn = plan_fn  # joint-target goals: (q0, q1) -> TimedTrajectory, collision-checked
        self.robot_model = robot_model  # for the tf topic (None: no transforms published)
        self.tf_rate_hz = tf_rate_hz
        self.tf_static_period_s = tf_static_period_s
        self.arm_service: ArmService | None = None
        self.camera_service: CameraService | None = None
        self.ready = threading.Event()
        self.error = ""
        self._connected: list[Any] = []
        self._setup_failed = False  # a device did not come up: the arm is put back as found (teardown)

    def setup(self) -> None:
        try:
            self.arm.connect()
            self._connected.append(self.arm)
            # the joint state at each trigger comes straight from the arm samples (not back over the bus, whose
            # reader thread can lag on a busy host and would stamp a capture with where the arm was)
            arm = self.arm
            if self.base_device is not None:
                self.base_device.connect()
                self._connected.append(self.base_device)
                self.interlock = Interlock(self.arm, self.base_device, self.base_config).start()
                arm = InterlockedArm(self.arm, self.interlock)   # every arm goal passes the gate
                self.base = InterlockedBase(self.base_device, self.interlock)
            # a minute of samples at 100 Hz: a SIMULATED pair rendered on a busy machine is published long after
            # its trigger, and its joint state is interpolated from the samples around it (the camera service
            # falls back to the state it sampled when the trigger was acknowledged)
            history = JointStateHistory(capacity=6000)
            self.arm_service = ArmService(
                arm, self, self.arm_service_config, plan_fn=self.plan_fn,
                on_state=lambda st: history.add_values(int(st.stamp_ns), st.q, st.dq)).start()
            self.camera_service = CameraService(self.board, self.camera, self, history,
                                                calibration=self.stereo_model,
                                                options=self.camera_service_options)
            # the service connects the board, then the cameras: both are disconnected at teardown whichever of
            # them failed (a disconnect of one that never connected does nothing)
            self._connected += [self.camera, self.board]
            self.camera_service.start()
            log.info("drivers node up: %s", self.description)
            if self.robot_model is not None:
                self._tf_pub = self.publisher(topics.TF)
                self._tf_static_pub = latched_publisher(self, topics.TF_STATIC)
                threading.Thread(target=self._tf_loop, name="drivers-tf", daemon=True).start()
        except BaseException as e:
            self.error = f"{type(e).__name__}: {e}"
            self._setup_failed = True
            raise
        finally:
            self.ready.set()

    def transforms(self, q: np.ndarray, stamp_ns: int) -> m.FrameTransforms:
        """The arm's moving joints at joint state q (rad): link_base -> link1 -> ... -> link6, as Foxglove
        FrameTransforms named after the URDF links (so the URDF on `robot_description` moves in Foxglove and in
        Rerun's MCAP loader)."""
        rm = self.robot_model
        links = xarm6.LINK_NAMES
        poses = [rm.frame_pose(q, link) for link in links]
        return _frame_transforms(((links[i], links[i + 1], np.linalg.inv(poses[i]) @ poses[i + 1])
                                  for i in range(len(links) - 1)), stamp_ns)

    def set_map_odom(self, x: float, y: float, yaw: float) -> None:
        """map<-odom (planar: metres, radians), published as map -> odom from now on (module docstring)."""
        self.map_odom = (float(x), float(y), float(yaw))

    def base_transforms(self, stamp_ns: int | None = None) -> m.FrameTransforms | None:
        """map -> odom and odom -> base_link from the base's newest odometry pose (None: no base, or no odometry
        yet), stamped with the odometry's stamp (or `stamp_ns`). The first call without a correction fixes map
        at the base's pose then (map<-odom = that pose's inverse)."""
        st = self.base_device.state() if self.base_device is not None else None
        p = st.pose if st is not None else None
        if p is None:
            return None
        if self.map_odom is None:
            c, s = math.cos(p.yaw), math.sin(p.yaw)
            self.map_odom = (-(c * p.x + s * p.y), -(-s * p.x + c * p.y), -p.yaw)
        stamp = int(stamp_ns if stamp_ns is not None else (p.stamp_ns or time.time_ns()))
        return _frame_transforms((("map", ODOM_FRAME, planar_matrix(*self.map_odom)),
                                  (ODOM_FRAME, BASE_LINK, planar_matrix(p.x, p.y, p.yaw))), stamp)

    def static_transforms(self, stamp_ns: int) -> m.FrameTransforms:
        """The fixed part of the tree: map -> base_footprint (the same frame; with a base: base_link ->
        base_footprint, the base's own frame, see base_transforms), base_footprint -> link_base (the mount), link6 -> left optical frame (hand-eye) and left -> right optical frame: the stereo calibration's
        extrinsics when the node has a calibrated stereo model, else the robot description's nominal baseline."""
        rm = self.robot_model
        q0 = np.zeros(len(xarm6.JOINT_NAMES))
        T_flange = rm.frame_pose(q0, xarm6.FLANGE_LINK)
        T_left = rm.fk_camera(q0)
        T_left_right = getattr(self.stereo_model, "T_left_right", None)
        if T_left_right is None:
            T_left_right = np.linalg.inv(T_left) @ rm.fk_camera_right(q0)
        chain = (("map" if self.base_device is None else BASE_LINK, ROOT_LINK, np.eye(4)),
                 (ROOT_LINK, ARM_BASE_LINK, rm.frame_pose(q0, ARM_BASE_LINK)),
                 (xarm6.FLANGE_LINK, CAMERA_LEFT_FRAME, np.linalg.inv(T_flange) @ T_left),
                 (CAMERA_LEFT_FRAME, CAMERA_RIGHT_FRAME, np.asarray(T_left_right, dtype=float)))
        return _frame_transforms(chain, stamp_ns)

    def _tf_loop(self) -> None:
        period = 1.0 / self.tf_rate_hz
        next_static = 0.0
        while not self.stop_event.is_set():
            try:
                if time.monotonic() >= next_static:
                    self._tf_static_pub.put(self.static_transforms(time.time_ns()))
                    next_static = time.monotonic() + self.tf_static_period_s
                st = self.arm.read_state()
                self._tf_pub.put(self.transforms(np.asarray(st.q, dtype=float), st.stamp_ns or time.time_ns()))
                base_tf = self.base_transforms()
                if base_tf is not None:
                    self._tf_pub.put(base_tf)
            except Exception:  # noqa: BLE001 - a missed transform is not worth stopping the node for
                log.debug("tf: no arm state", exc_info=True)
            if self.stop_event.wait(period):
                return

    def teardown(self) -> None:
        # motion first: the base, then the arm
        if self.base_device in self._connected:
            try:
                self.base_device.stop()
            except Exception:  # noqa: BLE001 - shutting down: keep going
                log.exception("stopping the base")
        if self.arm in self._connected:   # an arm that never connected has nothing to stop
            try:
                self.arm.stop()
            except Exception:  # noqa: BLE001
                log.exception("stopping the arm")
        if self.interlock is not None:
            self.interlock.close()
        if self.camera_service is not None:
            try:
                self.camera_service.stop()
            except Exception:  # noqa: BLE001 - shutting down: keep going
                log.exception("stopping the camera service")
        if self.arm_service is not None:
            self.arm_service.close()
        restore = getattr(self.arm, "restore_controller", None)
        if self._setup_failed and self.arm in self._connected and restore is not None:
            try:   # nothing half-open: the motors and mode the arm's connect enabled go back as they were found
                if not restore():
                    log.warning("drivers: putting the arm back as it was found was NOT confirmed")
            except Exception:  # noqa: BLE001
                log.exception("putting the arm back as found")
        for dev in reversed(self._connected):
            try:
                dev.disconnect()
            except Exception:  # noqa: BLE001
                log.exception("disconnecting %r", dev)


ODOM_FRAME, BASE_LINK = "odom", "base_link"   # REP 105 names (Clearpath's odometry: odom -> base_link)


def planar_matrix(x: float, y: float, yaw: float) -> np.ndarray:
    """The 4x4 transform of a planar pose: translation (x, y, 0) m, rotation yaw rad about z."""
    c, s = math.cos(yaw), math.sin(yaw)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    T[0, 3], T[1, 3] = x, y
    return T


def _frame_transforms(chain, stamp_ns: int) -> m.FrameTransforms:
    """FrameTransforms of (parent, child, T_parent_child 4x4) triples, all stamped `stamp_ns`."""
    msg = m.FrameTransforms()
    for parent, child, T in chain:
        tf = msg.transforms.add(parent_frame_id=parent, child_frame_id=child)
        tf.timestamp.FromNanoseconds(int(stamp_ns))
        tf.translation.x, tf.translation.y, tf.translation.z = (float(v) for v in T[:3, 3])
        x, y, z, w = rotation_to_quaternion(T[:3, :3])
        tf.rotation.x, tf.rotation.y, tf.rotation.z, tf.rotation.w = x, y, z, w
    return msg
