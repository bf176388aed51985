"""Joint-space motion planning and time parameterization.

plan(q_start, q_goal):
1. the straight joint-space segment if every configuration on it (checked every
   CollisionOptions.segment_resolution_rad, max-norm) is collision-free;
2. otherwise OMPL RRTConnect in the joint box with the same collision check as state validity, then
   OMPL's path simplification (shortcutting), then a dense re-check of every straight piece;
3. Ruckig (community build) time parameterization through the waypoints: one rest-to-rest segment per
   straight piece with *phase synchronization*, so every joint follows the same normalized profile and
   the motion stays exactly on the checked straight line. `intermediate_positions` is never used (the
   community Ruckig sends those to a cloud service).
The result is sampled every `dt_s` and checked against the (scaled) limits and, sample by sample,
against the collision model before it is returned.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from robot_model import xarm6
from robot_model.collision import CollisionModel
from robot_model.config import MotionOptions  # noqa: F401 - re-exported
from robot_model.kinematics import RobotModel
from robot_model.trajectory import TimedTrajectory
from robot_model.xarm6 import JointLimits


_OMPL_SEEDED = False


class PlanningError(RuntimeError):
    """No valid motion was found; the message says why (invalid start/goal, timeout, ...)."""


@dataclass
class PlanInfo:
    """How the last plan was made."""

    method: str = ""  # "straight" | "rrtconnect" | "none"
    planning_time_s: float = 0.0
    n_waypoints: int = 0
    path_length_rad: float = 0.0
    duration_s: float = 0.0
    waypoints: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))
    n_escaped_cells: int = 0  # map cells ignored because the start touched them


def _iteration_limit(max_iterations: int, max_time_s: float | None):
    """An OMPL termination condition that ends a solve after max_iterations checks (RRTConnect checks once per
    iteration) or, if max_time_s is set, after that many seconds, whichever comes first."""
    from ompl import base as ob

    count = [0]
    deadline = None if max_time_s is None else time.monotonic() + max_time_s

    def done() -> bool:
        count[0] += 1
        return count[0] > max_iterations or (deadline is not None and time.monotonic() > deadline)

    return ob.PlannerTerminationCondition(done)


def path_length(waypoints: np.ndarray) -> float:
    """Sum of Euclidean joint-space lengths of the pieces (rad)."""
    w = np.asarray(waypoints, float)
    return float(np.sum(np.linalg.norm(np.diff(w, axis=0), axis=1))) if len(w) > 1 else 0.0


def time_parameterize(waypoints, limits: JointLimits, dt_s: float = 0.01) -> TimedTrajectory:
    """Jerk-limited rest-to-rest Ruckig segments through waypoints (K, 6), sampled every dt_s.

    Phase synchronization keeps each segment on the straight line between its waypoints. Limits are used
    as given (scale them first). Raises PlanningError if Ruckig rejects a segment.
    """
    from ruckig import InputParameter, Result, Ruckig, Synchronization, Trajectory

    W = np.asarray(waypoints, dtype=float)
    if W.ndim != 2 or W.shape[1] != xarm6.N_JOINTS or len(W) < 1:
        raise ValueError(f"waypoints: must have shape (K>=1, {xarm6.N_JOINTS}), got {W.shape}")
    for k, w in enumerate(W):
        limits.check_position(w, what=f"waypoint {k}")
    # drop repeated waypoints
    keep = [0] + [k for k in range(1, len(W)) if np.max(np.abs(W[k] - W[k - 1])) > 1e-9]
    W = W[keep]
    if len(W) == 1:
        return TimedTrajectory.stationary(W[0])
    otg = Ruckig(xarm6.N_JOINTS)
    segs: list = []
    for k in range(len(W) - 1):
        inp = InputParameter(xarm6.N_JOINTS)
        inp.current_position = W[k].tolist()
        inp.current_velocity = [0.0] * 6
        inp.current_acceleration = [0.0] * 6
        inp.target_position = W[k + 1].tolist()
        inp.target_velocity = [0.0] * 6
        inp.target_acceleration = [0.0] * 6
        inp.max_velocity = limits.velocity.tolist()
        inp.max_acceleration = limits.acceleration.tolist()
        inp.max_jerk = limits.jerk.tolist()
        inp.synchronization = Synchronization.Phase
        traj = Trajectory(xarm6.N_JOINTS)
        res = otg.calculate(inp, traj)
        if res not in (Result.Working, Result.Finished):
            raise PlanningError(f"Ruckig rejected segment {k} ({W[k].round(4).tolist()} -> "
                                f"{W[k + 1].round(4).tolist()}): {res}")
        segs.append(traj)
    starts = np.concatenate([[0.0], np.cumsum([s.duration for s in segs])])
    total = float(starts[-1])
    n = max(int(math.ceil(total / dt_s - 1e-9)), 1)
    t = np.minimum(np.arange(n + 1) * dt_s, total)
    t[-1] = total
    q = np.empty((n + 1, 6))
    qd = np.empty((n + 1, 6))
    qdd = np.empty((n + 1, 6))
    seg_idx = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(segs) - 1)
    for i, (ti, si) in enumerate(zip(t, seg_idx)):
        p, v, a = segs[si].at_time(min(ti - starts[si], segs[si].duration))
        q[i], qd[i], qdd[i] = p, v, a
    q[-1], qd[-1], qdd[-1] = W[-1], 0.0, 0.0
    # tiny numerical excursions past a limit at a waypoint on the boundary
    q = np.clip(q, limits.lower, limits.upper)
    return TimedTrajectory(t, q, qd, qdd)


class MotionPlanner:
    """Collision-free joint-space planner + Ruckig time parameterization for the arm."""

    def __init__(self, model: RobotModel, collision: CollisionModel, options: MotionOptions | None = None):
        self.model = model
        self.collision = collision
        self.options = options or model.cfg.motion
        self.limits = collision.limits
        self.last_info = PlanInfo()

    @property
    def time_limits(self) -> JointLimits:
        """The joint limits scaled by the options' velocity/acceleration/jerk scales."""
        o = self.options
        return self.limits.scaled(o.velocity_scale, o.acceleration_scale, o.jerk_scale)

    # ----------------------------------------------------------------- checks
    def _check_endpoint(self, q, what: str) -> np.ndarray:
        q = np.asarray(q, dtype=float).reshape(-1)
        self.limits.check_position(q, what=what)
        if self.collision.in_collision(q):
            parts = ", ".join(self.collision.colliding_parts(q)) or "unknown"
            raise PlanningError(f"{what} is in collision ({parts}): {np.round(q, 4).tolist()}")
        return q

    def _path_valid(self, W: np.ndarray) -> bool:
        return all(self.collision.segment_valid(W[k], W[k + 1]) for k in range(len(W) - 1))

    # ----------------------------------------------------------------- planning
    def _start_escape_cells(self, qs: np.ndarray) -> np.ndarray:
        """Map cells to ignore so that a start touching only map voxels can move (see MotionOptions)."""
        if not self.collision.in_collision(qs):
            return np.zeros((0, 3), np.int64)
        parts = self.collision.colliding_parts(qs)
        if self.options.escape_start_collision and parts and all(p.startswith("map:") for p in parts):
            return self.collision.map_cells_touching(qs)
        raise PlanningError(f"start is in collision ({', '.join(parts) or 'unknown'}): {np.round(qs, 4).tolist()}")

    def plan_path(self, q_start, q_goal) -> np.ndarray:
        """Collision-free joint waypoints (K, 6) from q_start to q_goal (rad); raises PlanningError."""
        qs = np.asarray(q_start, dtype=float).reshape(-1)
        self.limits.check_position(qs, what="start")
        with self.collision.ignoring_cells(self._start_escape_cells(qs)):
            return self._plan_path(qs, q_goal)

    def _plan_path(self, qs: np.ndarray, q_goal) -> np.ndarray:
        t0 = time.perf_counter()
        qg = self._check_endpoint(q_goal, "goal")
        if self.options.try_straight_first and self.collision.segment_valid(qs, qg):
            W = np.vstack([qs, qg])
            self.last_info = PlanInfo("straight", time.perf_counter() - t0, 2, path_length(W), 0.0, W)
            return W
        method = "via_point"
        W = self._via_point(qs, qg)
        if W is None:
            method = "rrtconnect"
            W = self._rrt_connect(qs, qg)
        W = self._shortcut(W)
        self.last_info = PlanInfo(method, time.perf_counter() - t0, len(W), path_length(W), 0.0, W)
        return W

    def _rng(self) -> np.random.Generator:
        seed = self.options.random_seed
        return np.random.default_rng(None if seed is None else seed)

    def _via_point(self, qs: np.ndarray, qg: np.ndarray) -> np.ndarray | None:
        """The shortest valid path qs -> v -> qg over random via points v ~ N((qs+qg)/2, sigma^2), or None."""
        n = self.options.n_via_points
        if n == 0:
            return None
        rng = self._rng()
        V = (qs + qg) / 2 + rng.normal(0.0, self.options.via_point_sigma_rad, size=(n, xarm6.N_JOINTS))
        inside = np.all((V >= self.limits.lower) & (V <= self.limits.upper), axis=1)
        V = V[inside]
        V = V[~self.collision.in_collision_batch(V)] if len(V) else V
        if len(V) == 0:
            return None
        lengths = np.linalg.norm(V - qs, axis=1) + np.linalg.norm(qg - V, axis=1)
        for k in np.argsort(lengths):
            v = V[k]
            if self.collision.segment_first_collision(qs, v) is None and \
                    self.collision.segment_first_collision(v, qg) is None:
                return np.vstack([qs, v, qg])
        return None

    def _shortcut(self, W: np.ndarray) -> np.ndarray:
        """Random shortcutting: replace the path between two random points on it by a straight piece when
        that piece is valid and shorter. Ends are kept."""
        W = np.asarray(W, float)
        if len(W) <= 2 or self.options.shortcut_iterations == 0:
            return W
        rng = self._rng()
        for _ in range(self.options.shortcut_iterations):
            seg_len = np.linalg.norm(np.diff(W, axis=0), axis=1)
            cum = np.concatenate([[0.0], np.cumsum(seg_len)])
            total = cum[-1]
            if total <= 0 or len(W) <= 2:
                break
            a, b = np.sort(rng.uniform(0, total, 2))
            ia = int(np.clip(np.searchsorted(cum, a, side="right") - 1, 0, len(W) - 2))
            ib = int(np.clip(np.searchsorted(cum, b, side="right") - 1, 0, len(W) - 2))
            if ia == ib:
                continue
            pa = W[ia] + (W[ia + 1] - W[ia]) * ((a - cum[ia]) / max(seg_len[ia], 1e-12))
            pb = W[ib] + (W[ib + 1] - W[ib]) * ((b - cum[ib]) / max(seg_len[ib], 1e-12))
            if np.linalg.norm(pb - pa) >= (b - a) - 1e-9:
                continue
            if self.collision.segment_first_collision(pa, pb) is None:
                W = np.vstack([W[: ia + 1], pa[None], pb[None], W[ib + 1:]])
        # drop waypoints whose removal keeps the path valid (straightens shortcut corners)
        k = 1
        while k < len(W) - 1:
            if self.collision.segment_first_collision(W[k - 1], W[k + 1]) is None:
                W = np.delete(W, k, axis=0)
            else:
                k += 1
        return W

    def _rrt_connect(self, qs: np.ndarray, qg: np.ndarray) -> np.ndarray:
        from ompl import base as ob
        from ompl import geometric as og
        from ompl import util as ou

        ou.setLogLevel(ou.LOG_WARN)
        global _OMPL_SEEDED
        if self.options.random_seed is not None and not _OMPL_SEEDED:
            # OMPL takes a seed only before its first random number (once per process); it refuses 0
            ou.RNG.setSeed(int(self.options.random_seed) + 1)
            _OMPL_SEEDED = True
        n = xarm6.N_JOINTS
        space = ob.RealVectorStateSpace(n)
        bounds = ob.RealVectorBounds(n)
        for i in range(n):
            bounds.setLow(i, float(self.limits.lower[i]))
            bounds.setHigh(i, float(self.limits.upper[i]))
        space.setBounds(bounds)
        ss = og.SimpleSetup(space)
        col = self.collision

        def valid(state) -> bool:
            q = np.array([state[i] for i in range(n)])
            return not col.in_collision(q)

        ss.setStateValidityChecker(valid)
        si = ss.getSpaceInformation()
        # OMPL's resolution is a fraction of the space's extent (Euclidean); match our max-norm step.
        si.setStateValidityCheckingResolution(
            self.collision.options.segment_resolution_rad / space.getMaximumExtent())
        start, goal = space.allocState(), space.allocState()
        for i in range(n):
            start[i], goal[i] = float(qs[i]), float(qg[i])
        ss.setStartAndGoalStates(start, goal)
        planner = og.RRTConnect(si)
        if self.options.rrt_range_rad > 0:
            planner.setRange(self.options.rrt_range_rad)
        ss.setPlanner(planner)
        status = ss.solve(_iteration_limit(self.options.rrt_max_iterations, self.options.planning_time_s))
        if not (bool(status) and ss.haveExactSolutionPath()):
            raise PlanningError(f"RRTConnect found no path in {self.options.rrt_max_iterations} iterations "
                                f"({status}) from {np.round(qs, 3).tolist()} to {np.round(qg, 3).tolist()}")
        if self.options.simplify_time_s > 0:
            ss.simplifySolution(self.options.simplify_time_s)
        path = ss.getSolutionPath()
        W = np.array([[path.getState(k)[i] for i in range(n)] for k in range(path.getStateCount())])
        W[0], W[-1] = qs, qg
        if not self._path_valid(W):
            # OMPL checks at a Euclidean resolution; refine any piece our max-norm check rejects
            raise PlanningError("RRTConnect path failed the dense re-check of its straight pieces")
        return W

    def plan(self, q_start, q_goal) -> TimedTrajectory:
        """Time-parameterized collision-free trajectory from q_start to q_goal (rad).

        Sampled every options.dt_s within the scaled limits; raises PlanningError if there is none.
        """
        qs = np.asarray(q_start, dtype=float).reshape(-1)
        self.limits.check_position(qs, what="start")
        escape = self._start_escape_cells(qs)
        with self.collision.ignoring_cells(escape):
            W = self._plan_path(qs, q_goal)
            lim = self.time_limits
            traj = time_parameterize(W, lim, self.options.dt_s)
            traj.check_limits(lim)
            bad = self.collision.in_collision_batch(traj.q)
            if np.any(bad):
                k = int(np.argmax(bad))
                raise PlanningError(f"time-parameterized trajectory collides at t = {traj.t_s[k]:.3f} s "
                                    f"({', '.join(self.collision.colliding_parts(traj.q[k]))})")
        self.last_info.duration_s = traj.duration_s
        self.last_info.n_escaped_cells = int(len(escape))
        return traj

    def plan_to_camera(self, q_start, target, optical_axis=None, max_ik_solutions: int = 4,
                       accept_path_rad: float = 2.0) -> tuple[TimedTrajectory, np.ndarray]:
        """Trajectory that brings the left optical frame to a target (see RobotModel.ik_camera_solutions).

        Tries up to max_ik_solutions collision-free IK solutions (seeded with q_start first) and keeps the
        shortest joint path; stops early at a path shorter than accept_path_rad (as the paper's code did).
        Returns (trajectory, q_goal). Raises PlanningError if no solution can be planned to.
        """
        q_start = np.asarray(q_start, dtype=float)
        sols = self.model.ik_camera_solutions(target, optical_axis, seeds=q_start[None, :],
                                              accept=self.collision.is_valid, max_solutions=max_ik_solutions)
        if not sols:
            raise PlanningError("no collision-free IK solution for the camera target")
        best: tuple[float, TimedTrajectory, np.ndarray] | None = None
        errors = []
        for q_goal in sorted(sols, key=lambda s: float(np.linalg.norm(s - q_start))):
            try:
                traj = self.plan(q_start, q_goal)
            except PlanningError as e:
                errors.append(str(e))
                continue
            length = self.last_info.path_length_rad
            if best is None or length < best[0]:
                best = (length, traj, q_goal)
            if length < accept_path_rad:
                break
        if best is None:
            raise PlanningError(f"no IK solution could be planned to: {'; '.join(errors)}")
        return best[1], best[2]
