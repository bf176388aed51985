"""Forward and inverse kinematics of the robot with pinocchio.

All poses are 4x4 homogeneous matrices in the map frame (= base footprint, z up) unless a function says
otherwise. The camera frame is the left optical frame (z = optical axis, x right, y down).
"""
from __future__ import annotations

import threading

import math
from collections.abc import Callable, Iterable

import numpy as np
import pinocchio as pin

from robot_model import xarm6
from robot_model.config import RobotConfig
from robot_model.dls_ik import dls_ik
from robot_model.fast_fk import joint_origin_matrices
from robot_model.urdf import ARM_BASE_LINK, CAMERA_LEFT_FRAME, CAMERA_RIGHT_FRAME, build_urdf
from robot_model.xarm6 import XARM6_LIMITS, JointLimits


def _unit(v, name: str) -> np.ndarray:
    v = np.asarray(v, dtype=float).reshape(-1)
    n = np.linalg.norm(v)
    if v.shape != (3,) or not np.isfinite(n) or n < 1e-9:
        raise ValueError(f"{name}: must be a non-zero 3-vector, got {v.tolist()}")
    return v / n


def upright_camera_rotation(optical_axis, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """Rotation (3x3, map frame) of a camera looking along optical_axis with image "down" (+y) toward -up.

    z = axis; y = -(up - (up.z) z)/|...|; x = y x z. If the axis is (anti)parallel to up, the world x axis
    stands in for up.
    """
    z = _unit(optical_axis, "optical_axis")
    up = np.asarray(up, dtype=float)
    y = -(up - up.dot(z) * z)
    if np.linalg.norm(y) < 1e-6:
        alt = np.array([1.0, 0.0, 0.0])
        y = -(alt - alt.dot(z) * z)
    y /= np.linalg.norm(y)
    x = np.cross(y, z)
    return np.column_stack([x, y, z])


def camera_roll_deg(R_map_camera: np.ndarray, up=(0.0, 0.0, 1.0)) -> float:
    """Angle (deg) between the camera's +y and the upright camera's +y for the same optical axis."""
    R_up = upright_camera_rotation(R_map_camera[:, 2], up)
    c = float(np.clip(R_map_camera[:, 1].dot(R_up[:, 1]), -1.0, 1.0))
    return math.degrees(math.acos(c))


class RobotModel:
    """pinocchio model of the robot built from the generated URDF (robot_model.urdf.build_urdf).

    Thread-safe: every thread gets its own pinocchio Data (the FK/IK work buffers), so the camera thread
    rendering at FK(q), the drivers' tf publisher and the inspection loop can share one model."""

    def __init__(self, cfg: RobotConfig | None = None, limits: JointLimits = XARM6_LIMITS):
        self.cfg = cfg or RobotConfig()
        self.limits = limits
        self.urdf = build_urdf(self.cfg, digits=None)  # exact numbers: FK equals the DH table to round-off
        self.model = pin.buildModelFromXML(self.urdf)
        self._local = threading.local()
        if self.model.nq != xarm6.N_JOINTS:
            raise RuntimeError(f"URDF model has nq={self.model.nq}, expected {xarm6.N_JOINTS}")
        self._fid_flange = self.model.getFrameId(xarm6.FLANGE_LINK)
        self._fid_base = self.model.getFrameId(ARM_BASE_LINK)
        self._fid_cam = self.model.getFrameId(CAMERA_LEFT_FRAME)
        self._fid_cam_right = self.model.getFrameId(CAMERA_RIGHT_FRAME)
        self.T_map_armbase = self.cfg.T_footprint_armbase
        self.T_flange_camera = self.cfg.T_flange_camera

        self.T_camera_flange = np.linalg.inv(self.T_flange_camera)
        self._rng = np.random.default_rng(self.cfg.ik.random_seed)
        self._T_base_c = np.ascontiguousarray(self.T_map_armbase)
        self._origins_c = np.ascontiguousarray(joint_origin_matrices())
        self._T_cam_c = np.ascontiguousarray(self.T_flange_camera)
        # no camera position farther than this from the shoulder (joint2 axis point) is reachable
        self._shoulder = (self.T_map_armbase @ np.array([0.0, 0.0, xarm6.JOINT_ORIGINS[0][0][2], 1.0]))[:3]
        self.max_reach_m = float(sum(np.linalg.norm(xarm6.JOINT_ORIGINS[i][0]) for i in (2, 3, 4, 5))
                                 + np.linalg.norm(self.cfg.camera_mount_xyz_m))

    @property
    def data(self) -> "pin.Data":
        """This thread's pinocchio Data (created on first use in each thread)."""
        d = getattr(self._local, "data", None)
        if d is None:
            d = self._local.data = self.model.createData()
        return d

    # ------------------------------------------------------------------ forward kinematics
    def _q(self, q) -> np.ndarray:
        q = np.asarray(q, dtype=float).reshape(-1)
        if q.shape != (xarm6.N_JOINTS,):
            raise ValueError(f"q: must have {xarm6.N_JOINTS} joint values, got shape {q.shape}")
        return q

    def frame_pose(self, q, frame: str) -> np.ndarray:
        """Pose (4x4, map frame) of a URDF frame/link named `frame` at configuration q (rad)."""
        if not self.model.existFrame(frame):
            raise ValueError(f"frame: no frame named {frame!r} in the robot model")
        pin.framesForwardKinematics(self.model, self.data, self._q(q))
        return self.data.oMf[self.model.getFrameId(frame)].homogeneous.copy()

    def fk_flange(self, q, frame: str = "map") -> np.ndarray:
        """Flange (link6) pose at q: in the map frame, or in the arm base frame with frame="arm_base"."""
        pin.framesForwardKinematics(self.model, self.data, self._q(q))
        T = self.data.oMf[self._fid_flange].homogeneous.copy()
        if frame == "map":
            return T
        if frame == "arm_base":
            return np.linalg.inv(self.data.oMf[self._fid_base].homogeneous) @ T
        raise ValueError(f"frame: must be 'map' or 'arm_base', got {frame!r}")

    def fk_camera(self, q) -> np.ndarray:
        """T_map_leftoptical (4x4) at q."""
        pin.framesForwardKinematics(self.model, self.data, self._q(q))
        return self.data.oMf[self._fid_cam].homogeneous.copy()

    def fk_camera_right(self, q) -> np.ndarray:
        """T_map_rightoptical (4x4) at q."""
        pin.framesForwardKinematics(self.model, self.data, self._q(q))
        return self.data.oMf[self._fid_cam_right].homogeneous.copy()

    def camera_jacobian(self, q) -> np.ndarray:
        """6x6 Jacobian of the left optical frame, world-aligned: [v (m/s); omega (rad/s)] = J qd."""
        q = self._q(q)
        pin.framesForwardKinematics(self.model, self.data, q)
        return pin.computeFrameJacobian(self.model, self.data, q, self._fid_cam, pin.LOCAL_WORLD_ALIGNED)

    def flange_pose_for_camera(self, T_map_camera: np.ndarray) -> np.ndarray:
        """The flange pose that puts the left optical frame at T_map_camera: T_map_flange = T_map_cam T_cam_flange."""
        return np.asarray(T_map_camera, dtype=float) @ self.T_camera_flange

    # ------------------------------------------------------------------ inverse kinematics
    def default_seeds(self, n_random: int | None = None) -> np.ndarray:
        """The paper's hint configurations, then n_random uniform samples inside the joint limits (K, 6)."""
        n_random = self.cfg.ik.n_random_seeds if n_random is None else n_random
        rnd = self._rng.uniform(self.limits.lower, self.limits.upper, size=(n_random, xarm6.N_JOINTS))
        hints = np.clip(xarm6.IK_HINTS_Q, self.limits.lower, self.limits.upper)
        return np.vstack([hints, rnd])

    def _solve_one(self, q0: np.ndarray, p_t: np.ndarray, z_t: np.ndarray, R_t: np.ndarray | None):
        """DLS from seed q0 (compiled kernel, robot_model.dls_ik). Returns (q, converged); convergence is
        re-checked with pinocchio's FK."""
        opt = self.cfg.ik
        mode = 0 if R_t is None else 1
        q, ok, _ = dls_ik(np.asarray(q0, float), self.limits.lower, self.limits.upper, self._T_base_c,
                          self._origins_c, self._T_cam_c, p_t, z_t, np.eye(3) if R_t is None else R_t, mode,
                          opt.damping, opt.max_iterations, opt.position_tolerance_m, opt.angle_tolerance_rad,
                          opt.max_step_rad, opt.stall_iterations)
        if not ok:
            return q, False
        T = self.fk_camera(q)
        ang_ok = (math.acos(float(np.clip(T[:3, 2] @ z_t, -1, 1))) if R_t is None
                  else float(np.linalg.norm(pin.log3(R_t @ T[:3, :3].T))))
        ok = np.linalg.norm(T[:3, 3] - p_t) < opt.position_tolerance_m * 1.01 and \
            ang_ok < opt.angle_tolerance_rad * 1.01
        return q, bool(ok)

    def _targets(self, target, optical_axis):
        target = np.asarray(target, dtype=float)
        roll_tol = self.cfg.camera_roll_tolerance_deg
        if target.shape == (4, 4):
            p_t = target[:3, 3].copy()
            z_t = _unit(target[:3, 2], "target[:3, 2]") if optical_axis is None else _unit(optical_axis, "optical_axis")
            R_given = target[:3, :3] if optical_axis is None else None
        elif target.shape == (3,):
            if optical_axis is None:
                raise ValueError("optical_axis: required when the target is a position (3,)")
            p_t, z_t, R_given = target.copy(), _unit(optical_axis, "optical_axis"), None
        else:
            raise ValueError(f"target: must be a 4x4 pose or a 3-vector position, got shape {target.shape}")
        R_t = None
        if roll_tol is not None:
            R_t = upright_camera_rotation(z_t)
            if R_given is not None and camera_roll_deg(R_given) <= roll_tol:
                R_t = R_given
        return p_t, z_t, R_t

    def ik_camera_solutions(self, target, optical_axis=None, seeds: Iterable | None = None,
                            accept: Callable[[np.ndarray], bool] | None = None,
                            max_solutions: int = 1, use_default_seeds: bool = True) -> list[np.ndarray]:
        """Joint configurations (rad) putting the left optical frame at a target, one per converged seed.

        target: T_map_camera (4x4) or a map-frame position (3,) with `optical_axis` (3,). With roll free
        (RobotConfig.camera_roll_tolerance_deg None) only the position and the optical axis are matched;
        otherwise the rotation is matched too (the given one if within the roll tolerance of upright, else
        the upright one). Seeds: the caller's (first, e.g. the current state), then the paper's 8 hints and
        random ones. Solutions outside the joint limits, duplicates (< 1e-3 rad) and those `accept` rejects
        (e.g. a collision check) are skipped. Targets outside the workspace box give [].
        """
        p_t, z_t, R_t = self._targets(target, optical_axis)
        if not self.cfg.in_workspace(p_t) or np.linalg.norm(p_t - self._shoulder) > self.max_reach_m + 1e-6:
            return []
        seed_list = [] if seeds is None else [self._q(s) for s in np.atleast_2d(np.asarray(seeds, dtype=float))]
        if use_default_seeds:
            seed_list.extend(self.default_seeds())
        sols: list[np.ndarray] = []
        for s in seed_list:
            q, ok = self._solve_one(s, p_t, z_t, R_t)
            if not ok or not self.limits.within(q):
                continue
            if any(np.max(np.abs(q - o)) < 1e-3 for o in sols):
                continue
            if accept is not None and not accept(q):
                continue
            sols.append(q)
            if len(sols) >= max_solutions:
                break
        return sols

    def ik_camera(self, target, optical_axis=None, seeds: Iterable | None = None,
                  accept: Callable[[np.ndarray], bool] | None = None) -> np.ndarray | None:
        """The first IK solution for a camera target (see ik_camera_solutions), or None."""
        sols = self.ik_camera_solutions(target, optical_axis, seeds=seeds, accept=accept, max_solutions=1)
        return sols[0] if sols else None
