"""Feasibility of candidate views: can the arm put the camera there without touching the tree or itself?

Planning depends on a small callable interface, not on robot_model internals:

* ``check(T_map_cam, q_current) -> q_goal | None`` (required): joint goal (6,) rad that puts the left optical
  frame at the candidate T_map_cam (4,4), collision-free, or None.
* ``reachable(T_map_cam (N,4,4)) -> (N,) bool`` (optional, cheap): the paper's reachability-map pre-filter
  applied to every candidate before gains are computed (UPSTREAM.md §3.3). Missing = all reachable.
* ``workspace_sphere() -> (centre (3,), radius_m) | None`` (optional): the bounding sphere of the reachable
  workspace used by the frontier pre-filter (§2.4 item 2). Missing = no pre-filter.
* ``camera_pose(q) -> T_map_cam`` (optional): forward kinematics, so a decision can say where the camera
  really ends up (a roll-free IK may turn it about its optical axis).

`RobotFeasibility` adapts robot_model's RobotModel (IK), CollisionModel and ReachabilityMap to it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Feasibility(Protocol):
    """Decides whether (and with which joint goal) the arm can reach a camera pose."""

    def check(self, T_map_cam: np.ndarray, q_current: np.ndarray) -> np.ndarray | None:
        """Joint goal (6,) rad for the camera pose T_map_cam (4,4), map frame, or None if infeasible."""
        ...


def reachable_mask(feasibility: Any, T_map_cam: np.ndarray) -> np.ndarray:
    """The feasibility object's cheap pre-filter over poses (N,4,4); all True if it has none."""
    T = np.asarray(T_map_cam, dtype=np.float64).reshape(-1, 4, 4)
    fn = getattr(feasibility, "reachable", None)
    if fn is None:
        return np.ones(len(T), dtype=bool)
    mask = np.asarray(fn(T), dtype=bool).reshape(-1)
    if mask.shape != (len(T),):
        raise ValueError(f"feasibility.reachable: must return ({len(T)},) booleans, got shape {mask.shape}")
    return mask


def workspace_sphere(feasibility: Any) -> tuple[np.ndarray, float] | None:
    """The feasibility object's workspace bounding sphere, or None."""
    fn = getattr(feasibility, "workspace_sphere", None)
    if fn is None:
        return None
    sphere = fn()
    if sphere is None:
        return None
    c, r = sphere
    return np.asarray(c, dtype=np.float64).reshape(3), float(r)


@dataclass(frozen=True)
class RobotFeasibilityOptions:
    """Checks applied by RobotFeasibility.

    Fields:
        position_tolerance_m: the IK solution's camera position must be within this of the target.
        axis_tolerance_deg: ... and its optical axis within this angle of the target's.
        use_reachability: pre-filter candidates with the reachability map (paper: yes).
        ik_random_seeds: random IK seeds after the current joints and the paper's hints (paper: 0, its 9
            hints fill its 10 seeds); None = the robot model's own default. Each failed seed costs a full IK
            run: on 60 random tree-1 grid/cap candidates, 0 / 4 / 16 random seeds found the same 33
            solutions at 77 / 145 / 348 ms per candidate.
    """

    position_tolerance_m: float = 0.005
    axis_tolerance_deg: float = 2.0
    use_reachability: bool = True
    ik_random_seeds: int | None = 0

    def __post_init__(self) -> None:
        if self.ik_random_seeds is not None and (not isinstance(self.ik_random_seeds, int) or self.ik_random_seeds < 0):
            raise ValueError(f"ik_random_seeds: must be None or an integer >= 0, got {self.ik_random_seeds!r}")
        if not self.position_tolerance_m > 0.0:
            raise ValueError(f"position_tolerance_m: must be > 0, got {self.position_tolerance_m}")
        if not 0.0 < self.axis_tolerance_deg < 180.0:
            raise ValueError(f"axis_tolerance_deg: must be in (0, 180), got {self.axis_tolerance_deg}")


class RobotFeasibility:
    """Feasibility from robot_model: reachability map pre-filter, multi-seed IK, collision check.

    `check` solves IK for the camera pose seeded with the current joints first (then robot_model's hints and
    random seeds), rejects solutions that collide (robot self-collision, base, and the obstacles the caller
    gave the collision model, e.g. occupied voxels of the tree), and re-verifies the solution by forward
    kinematics and the joint limits, so a returned q_goal is always a valid, collision-free goal.
    """

    def __init__(self, robot_model: Any, collision: Any | None = None, reachability: Any | None = None,
                 options: RobotFeasibilityOptions | None = None) -> None:
        self.robot_model = robot_model
        self.collision = collision
        self.reachability = reachability
        self.options = options or RobotFeasibilityOptions()
        self.n_checks = 0

    def _collision_free(self, q: np.ndarray) -> bool:
        return self.collision is None or not bool(self.collision.in_collision(q))

    def reachable(self, T_map_cam: np.ndarray) -> np.ndarray:
        """(N,) bool: the reachability map accepts the camera position (and optical axis)."""
        T = np.asarray(T_map_cam, dtype=np.float64).reshape(-1, 4, 4)
        if self.reachability is None or not self.options.use_reachability:
            return np.ones(len(T), dtype=bool)
        many = getattr(self.reachability, "is_reachable_batch", None)
        if many is not None:
            return np.asarray(many(T[:, :3, 3], T[:, :3, 2]), dtype=bool).reshape(len(T))
        return np.array([bool(self.reachability.is_reachable(t[:3, 3], t[:3, 2])) for t in T], dtype=bool)

    def workspace_sphere(self) -> tuple[np.ndarray, float] | None:
        """The reachability map's bounding sphere (centre, radius) if it provides one."""
        if self.reachability is None:
            return None
        sphere = getattr(self.reachability, "bounding_sphere", None)
        if sphere is None:
            return None
        return sphere() if callable(sphere) else sphere

    def camera_pose(self, q: np.ndarray) -> np.ndarray:
        """T_map_cam (4,4) of the left optical frame at joints q (forward kinematics)."""
        return np.asarray(self.robot_model.fk_camera(q), dtype=np.float64)

    def check(self, T_map_cam: np.ndarray, q_current: np.ndarray) -> np.ndarray | None:
        """Joint goal (6,) for T_map_cam (4,4) that is in limits and collision-free, or None."""
        self.n_checks += 1
        T = np.asarray(T_map_cam, dtype=np.float64)
        seeds = None if q_current is None else np.asarray(q_current, dtype=np.float64).reshape(1, -1)
        n_random = self.options.ik_random_seeds
        if n_random is None or not hasattr(self.robot_model, "ik_camera_solutions"):
            q = self.robot_model.ik_camera(T, seeds=seeds, accept=self._collision_free)
        else:
            own = self.robot_model.default_seeds(n_random)
            seeds = own if seeds is None else np.vstack([seeds, own])
            sols = self.robot_model.ik_camera_solutions(T, seeds=seeds, accept=self._collision_free,
                                                        max_solutions=1, use_default_seeds=False)
            q = sols[0] if sols else None
        if q is None:
            return None
        q = np.asarray(q, dtype=np.float64)
        limits = getattr(self.robot_model, "limits", None)
        if limits is not None and not limits.within(q):
            return None
        if not self._collision_free(q):
            return None
        T_reached = np.asarray(self.robot_model.fk_camera(q))
        if np.linalg.norm(T_reached[:3, 3] - T[:3, 3]) > self.options.position_tolerance_m:
            return None
        cos_axis = float(np.clip(T_reached[:3, 2] @ T[:3, 2], -1.0, 1.0))
        if math.degrees(math.acos(cos_axis)) > self.options.axis_tolerance_deg:
            return None
        return q
