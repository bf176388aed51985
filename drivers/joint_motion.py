"""Jerk-limited joint-space time laws the drivers generate themselves (Ruckig, community build, offline).

- `point_to_point`: rest-to-rest straight joint-space move from a commanded state to a joint target, for
  `arm/goal` requests that carry a joint target instead of a trajectory. It checks no collisions: goals
  that need collision-free paths come planned (robot_model.motion) as trajectories.
- `braking`: from a commanded state (q, qd, qdd) to standstill as fast as the limits allow, for `hold()`
  during a motion: the arm decelerates smoothly instead of stopping dead.

Ruckig's `intermediate_positions` is never used (the community build sends it to a cloud service).
"""
from __future__ import annotations

import numpy as np

from robot_model.trajectory import TimedTrajectory
from robot_model.xarm6 import JointLimits


def _sample(traj, dt_s: float, dof: int) -> TimedTrajectory:
    duration = float(traj.duration)
    n = max(int(np.ceil(duration / dt_s - 1e-9)), 1)
    t = np.minimum(np.arange(n + 1) * dt_s, duration)
    t[-1] = duration
    if duration <= 0.0:
        t = np.zeros(1)
    q = np.empty((t.size, dof))
    qd = np.empty_like(q)
    qdd = np.empty_like(q)
    for i, ti in enumerate(t):
        p, v, a = traj.at_time(float(ti))
        q[i], qd[i], qdd[i] = p, v, a
    return TimedTrajectory(t, q, qd, qdd)


def point_to_point(q_start: np.ndarray, q_goal: np.ndarray, limits: JointLimits, dt_s: float = 0.004,
                   velocity_scale: float = 1.0) -> TimedTrajectory:
    """Time-optimal jerk-limited rest-to-rest joint move q_start -> q_goal (rad), sampled every dt_s.

    The limits' velocity is multiplied by velocity_scale in (0, 1] and 2% is kept as margin so that the
    sampled trajectory passes `check_limits` despite interpolation.
    """
    from ruckig import InputParameter, Result, Ruckig, Trajectory

    q_start = np.asarray(q_start, dtype=float).reshape(-1)
    q_goal = np.asarray(q_goal, dtype=float).reshape(-1)
    dof = q_start.size
    if np.allclose(q_start, q_goal, atol=1e-9):
        return TimedTrajectory.stationary(q_goal)
    lim = limits.scaled(velocity_scale) if velocity_scale != 1.0 else limits
    inp = InputParameter(dof)
    inp.current_position = q_start.tolist()
    inp.current_velocity = [0.0] * dof
    inp.current_acceleration = [0.0] * dof
    inp.target_position = q_goal.tolist()
    inp.target_velocity = [0.0] * dof
    inp.target_acceleration = [0.0] * dof
    inp.max_velocity = (lim.velocity * 0.98).tolist()
    inp.max_acceleration = (lim.acceleration * 0.98).tolist()
    inp.max_jerk = (lim.jerk * 0.98).tolist()
    traj = Trajectory(dof)
    res = Ruckig(dof).calculate(inp, traj)
    if res not in (Result.Working, Result.Finished):
        raise ValueError(f"ruckig: no trajectory from {q_start.tolist()} to {q_goal.tolist()} ({res})")
    return _sample(traj, dt_s, dof)


def braking(q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, limits: JointLimits,
            dt_s: float = 0.004) -> TimedTrajectory:
    """Jerk-limited deceleration from the commanded state (q, qd, qdd) to zero velocity and acceleration."""
    from ruckig import ControlInterface, InputParameter, Result, Ruckig, Trajectory

    q = np.asarray(q, dtype=float).reshape(-1)
    dof = q.size
    inp = InputParameter(dof)
    inp.control_interface = ControlInterface.Velocity
    inp.current_position = q.tolist()
    inp.current_velocity = np.clip(np.asarray(qd, dtype=float), -limits.velocity, limits.velocity).tolist()
    inp.current_acceleration = np.clip(np.asarray(qdd, dtype=float), -limits.acceleration,
                                       limits.acceleration).tolist()
    inp.target_velocity = [0.0] * dof
    inp.target_acceleration = [0.0] * dof
    inp.max_velocity = limits.velocity.tolist()
    inp.max_acceleration = limits.acceleration.tolist()
    inp.max_jerk = limits.jerk.tolist()
    traj = Trajectory(dof)
    res = Ruckig(dof).calculate(inp, traj)
    if res not in (Result.Working, Result.Finished):
        return TimedTrajectory.stationary(q)
    return _sample(traj, dt_s, dof)
