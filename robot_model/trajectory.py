"""A time-parameterized joint trajectory: samples of position, velocity and acceleration over time.

This is the object the motion planner produces and the arm driver streams. Times are seconds from the
trajectory start; joints in rad, rad/s, rad/s^2.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from robot_model.xarm6 import JOINT_NAMES, JointLimitError, JointLimits


class TrajectoryLimitError(JointLimitError):
    """A trajectory sample exceeds a position, velocity, acceleration or jerk limit."""


@dataclass
class TimedTrajectory:
    """Joint trajectory sampled at times t_s (N,) with q, qd, qdd of shape (N, 6).

    t_s starts at 0 and is strictly increasing. Between samples, `sample` interpolates q with a cubic
    Hermite spline through (q, qd) and qd, qdd linearly, so sampling at the stored times returns the
    stored values exactly.
    """

    t_s: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray

    def __post_init__(self) -> None:
        self.t_s = np.asarray(self.t_s, dtype=float).reshape(-1)
        n = self.t_s.shape[0]
        if n < 1:
            raise ValueError("t_s: must have at least one sample, got 0")
        for name in ("q", "qd", "qdd"):
            arr = np.asarray(getattr(self, name), dtype=float)
            if arr.ndim != 2 or arr.shape[0] != n:
                raise ValueError(f"{name}: must have shape ({n}, dof) matching t_s, got {arr.shape}")
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"{name}: must be finite")
            setattr(self, name, arr)
        if not (self.q.shape == self.qd.shape == self.qdd.shape):
            raise ValueError(f"q, qd, qdd: shapes must agree, got {self.q.shape}, {self.qd.shape}, {self.qdd.shape}")
        if abs(self.t_s[0]) > 1e-12:
            raise ValueError(f"t_s: must start at 0, got {self.t_s[0]}")
        if n > 1 and np.any(np.diff(self.t_s) <= 0):
            raise ValueError("t_s: must be strictly increasing")

    @property
    def duration_s(self) -> float:
        """Time of the last sample (s)."""
        return float(self.t_s[-1])

    @property
    def n_samples(self) -> int:
        return int(self.t_s.shape[0])

    @property
    def dof(self) -> int:
        return int(self.q.shape[1])

    @property
    def q_start(self) -> np.ndarray:
        return self.q[0].copy()

    @property
    def q_end(self) -> np.ndarray:
        return self.q[-1].copy()

    @classmethod
    def stationary(cls, q: np.ndarray) -> "TimedTrajectory":
        """A one-sample trajectory that holds q (zero duration)."""
        q = np.asarray(q, dtype=float).reshape(1, -1)
        z = np.zeros_like(q)
        return cls(np.zeros(1), q, z, z.copy())

    def sample(self, t_s: float | np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, qd, qdd) at time(s) t_s, clamped to [0, duration_s].

        A scalar t gives arrays of shape (dof,); an array of M times gives (M, dof).
        """
        scalar = np.ndim(t_s) == 0
        t = np.clip(np.atleast_1d(np.asarray(t_s, dtype=float)), 0.0, self.duration_s)
        if self.n_samples == 1:
            rep = (t.shape[0], 1)
            q, qd, qdd = np.tile(self.q[0], rep), np.tile(self.qd[0], rep), np.tile(self.qdd[0], rep)
        else:
            i = np.clip(np.searchsorted(self.t_s, t, side="right") - 1, 0, self.n_samples - 2)
            t0, t1 = self.t_s[i], self.t_s[i + 1]
            h = (t1 - t0)[:, None]
            s = ((t - t0) / (t1 - t0))[:, None]
            q0, q1, v0, v1 = self.q[i], self.q[i + 1], self.qd[i], self.qd[i + 1]
            # cubic Hermite basis
            h00 = 2 * s**3 - 3 * s**2 + 1
            h10 = s**3 - 2 * s**2 + s
            h01 = -2 * s**3 + 3 * s**2
            h11 = s**3 - s**2
            q = h00 * q0 + h10 * h * v0 + h01 * q1 + h11 * h * v1
            qd = (1 - s) * v0 + s * v1
            qdd = (1 - s) * self.qdd[i] + s * self.qdd[i + 1]
        if scalar:
            return q[0], qd[0], qdd[0]
        return q, qd, qdd

    def resampled(self, dt_s: float) -> "TimedTrajectory":
        """The trajectory sampled every dt_s seconds (the last sample lands exactly on duration_s)."""
        if dt_s <= 0:
            raise ValueError(f"dt_s: must be > 0, got {dt_s}")
        n = max(int(np.ceil(self.duration_s / dt_s - 1e-9)), 0)
        t = np.minimum(np.arange(n + 1) * dt_s, self.duration_s)
        if n >= 1:
            t[-1] = self.duration_s
        q, qd, qdd = self.sample(t)
        return TimedTrajectory(t, q, qd, qdd)

    def jerk(self) -> np.ndarray:
        """Finite-difference jerk (N-1, dof) between consecutive samples, rad/s^3."""
        if self.n_samples < 2:
            return np.zeros((0, self.dof))
        return np.diff(self.qdd, axis=0) / np.diff(self.t_s)[:, None]

    def check_limits(self, limits: JointLimits, rel_tol: float = 1e-3, check_jerk: bool = True) -> None:
        """Raise TrajectoryLimitError at the first sample exceeding a limit; return None if all are within.

        Positions must lie in [lower, upper] (absolute tolerance 1e-6 rad); |qd|, |qdd| and the
        finite-difference jerk must not exceed velocity, acceleration, jerk times (1 + rel_tol).
        """
        if self.dof != len(limits.lower):
            raise TrajectoryLimitError(f"trajectory has {self.dof} joints, limits have {len(limits.lower)}")
        pos_tol = 1e-6
        low = self.q < limits.lower - pos_tol
        high = self.q > limits.upper + pos_tol
        if np.any(low | high):
            k, j = np.argwhere(low | high)[0]
            raise TrajectoryLimitError(
                f"position: {JOINT_NAMES[j]} = {self.q[k, j]:.6f} rad at t = {self.t_s[k]:.4f} s (sample {k}) "
                f"is outside [{limits.lower[j]:.6f}, {limits.upper[j]:.6f}]")
        checks = [("velocity", self.qd, limits.velocity, "rad/s", self.t_s),
                  ("acceleration", self.qdd, limits.acceleration, "rad/s^2", self.t_s)]
        if check_jerk and self.n_samples >= 2:
            checks.append(("jerk", self.jerk(), limits.jerk, "rad/s^3", self.t_s[1:]))
        for name, values, lim, unit, times in checks:
            bad = np.abs(values) > lim * (1.0 + rel_tol)
            if np.any(bad):
                k, j = np.argwhere(bad)[0]
                raise TrajectoryLimitError(
                    f"{name}: |{JOINT_NAMES[j]}| = {abs(values[k, j]):.4f} {unit} at t = {times[k]:.4f} s "
                    f"(sample {k}) exceeds the limit {lim[j]:.4f} {unit}")
