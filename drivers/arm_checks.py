"""Pre-send checks of a trajectory against the arm's limits, shared by every `Arm` implementation.

Nothing reaches an arm unless `prepare_stream` accepted it. The checks, in order:
1. the speed scale is in (0, 1];
2. the time-scaled trajectory q(t*s) (t' = t/s, qd' = s*qd, qdd' = s^2*qdd) is within the position,
   velocity, acceleration (and jerk) limits (`TimedTrajectory.check_limits`);
3. the samples actually streamed at the stream period dt are within the position limits and every step
   obeys |q[k+1] - q[k]| <= v_max * (t[k+1] - t[k]) * (1 + step_tolerance) — this catches trajectories whose
   qd does not match their q;
4. the first sample is within `start_tolerance_rad` of the arm's current joints;
5. the workspace hook (e.g. a flange/camera box test by FK, which belongs to robot_model) accepts every
   streamed sample.
"""
from __future__ import annotations

from collections.abc import Callable

import numpy as np

from drivers.arm import TargetRejected
from robot_model.trajectory import TimedTrajectory, TrajectoryLimitError
from robot_model.xarm6 import JOINT_NAMES, JointLimitError, JointLimits

#: A workspace hook: takes q (6,) rad, returns True when the pose is allowed (or raises ValueError saying why).
WorkspaceCheck = Callable[[np.ndarray], bool]


def time_scaled(traj: TimedTrajectory, speed_scale: float) -> TimedTrajectory:
    """The same path run `speed_scale` times as fast: t' = t/s, q' = q, qd' = s*qd, qdd' = s^2*qdd."""
    if not 0.0 < speed_scale <= 1.0:
        raise TargetRejected(f"speed_scale: must be in (0, 1], got {speed_scale}")
    if speed_scale == 1.0:
        return traj
    s = float(speed_scale)
    return TimedTrajectory(traj.t_s / s, traj.q, traj.qd * s, traj.qdd * (s * s))


def check_joint_target(q: np.ndarray, limits: JointLimits, what: str = "joint target") -> np.ndarray:
    """q as a (6,) float array, or TargetRejected naming the joint outside its position limits."""
    q = np.asarray(q, dtype=float).reshape(-1)
    try:
        limits.check_position(q, what=what)
    except JointLimitError as e:
        raise TargetRejected(f"refused before sending: {e}") from None
    return q


def prepare_stream(traj: TimedTrajectory, limits: JointLimits, dt_s: float, speed_scale: float,
                   q_now: np.ndarray | None, start_tolerance_rad: float,
                   workspace_check: WorkspaceCheck | None = None, step_tolerance: float = 0.01,
                   check_jerk: bool = True) -> TimedTrajectory:
    """Check `traj` (see the module docstring) and return the samples to stream every dt_s seconds.

    Raises TargetRejected with the failing check, joint, time and values; nothing has been sent then.
    """
    if traj.dof != len(limits.lower):
        raise TargetRejected(f"trajectory: has {traj.dof} joints, the arm has {len(limits.lower)}")
    scaled = time_scaled(traj, speed_scale)
    try:
        scaled.check_limits(limits, check_jerk=check_jerk)
    except TrajectoryLimitError as e:
        raise TargetRejected(f"trajectory refused before sending (speed_scale {speed_scale:g}): {e}") from None
    samples = scaled.resampled(dt_s) if scaled.n_samples > 1 else scaled
    outside = (samples.q < limits.lower) | (samples.q > limits.upper)
    if np.any(outside):
        k, j = (int(v) for v in np.argwhere(outside)[0])
        raise TargetRejected(
            f"trajectory refused before sending: streamed sample {k} (t = {samples.t_s[k]:.4f} s) has "
            f"{JOINT_NAMES[j]} = {samples.q[k, j]:.6f} rad outside [{limits.lower[j]:.6f}, {limits.upper[j]:.6f}]")
    if samples.n_samples > 1:
        steps = np.abs(np.diff(samples.q, axis=0))
        allowed = limits.velocity[None, :] * np.diff(samples.t_s)[:, None] * (1.0 + step_tolerance) + 1e-9
        bad = steps > allowed
        if np.any(bad):
            k, j = (int(v) for v in np.argwhere(bad)[0])
            raise TargetRejected(
                f"trajectory refused before sending: step {k}->{k + 1} (t = {samples.t_s[k]:.4f} s) moves "
                f"{JOINT_NAMES[j]} by {steps[k, j]:.5f} rad in {samples.t_s[k + 1] - samples.t_s[k]:.4f} s = "
                f"{steps[k, j] / (samples.t_s[k + 1] - samples.t_s[k]):.3f} rad/s, over the limit "
                f"{limits.velocity[j]:.3f} rad/s (do q and qd agree?)")
    if q_now is not None:
        gap = np.abs(samples.q[0] - np.asarray(q_now, dtype=float))
        if float(gap.max()) > start_tolerance_rad:
            j = int(np.argmax(gap))
            raise TargetRejected(
                f"trajectory refused before sending: it starts {gap[j]:.4f} rad away from the arm on "
                f"{JOINT_NAMES[j]} (start {samples.q[0, j]:.5f}, arm {float(q_now[j]):.5f}; tolerance "
                f"{start_tolerance_rad} rad); plan from the current joint state")
    if workspace_check is not None:
        for k in range(samples.n_samples):
            try:
                ok = workspace_check(samples.q[k])
            except ValueError as e:
                raise TargetRejected(f"trajectory refused before sending: sample {k} (t = {samples.t_s[k]:.4f} s) "
                                     f"outside the workspace: {e}") from None
            if not ok:
                raise TargetRejected(
                    f"trajectory refused before sending: sample {k} (t = {samples.t_s[k]:.4f} s, "
                    f"q = {np.round(samples.q[k], 4).tolist()}) is outside the workspace box")
    return samples


def workspace_box_check(robot_model) -> WorkspaceCheck:
    """A WorkspaceCheck from a robot_model.kinematics.RobotModel: the flange and the left camera optical
    centre (map = footprint frame, by pinocchio FK) must both lie inside its config's workspace box
    (RobotConfig.workspace_min_m / workspace_max_m). Raises ValueError naming the point and the box."""
    cfg = robot_model.cfg

    def check(q: np.ndarray) -> bool:
        for name, T in (("flange", robot_model.fk_flange(q)), ("camera", robot_model.fk_camera(q))):
            p = T[:3, 3]
            if not cfg.in_workspace(p):
                raise ValueError(f"{name} at {np.round(p, 3).tolist()} m is outside the workspace box "
                                 f"{list(cfg.workspace_min_m)} .. {list(cfg.workspace_max_m)} m")
        return True

    return check
