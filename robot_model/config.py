"""Options dataclasses of the robot model: mounts, workspace box, base geometry, IK, collision, motion, and the
reachability map's (`[workspace]`). They import numpy only: reading a configuration does not load the numba
kernels of the modules that use them.

Field names are the TOML keys of the `[robot]` section (and `[robot.ik]`, `[robot.collision]`,
`[robot.motion]`). Frames: the map/world frame is the
robot's base footprint (z up); the arm base frame is UFACTORY's `link_base`; the flange is `link6`; the
camera frame is the left camera's optical frame (z forward, x right, y down).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


def _vec(name: str, value, n: int) -> tuple[float, ...]:
    arr = np.asarray(value, dtype=float).reshape(-1)
    if arr.shape != (n,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: must be {n} finite numbers, got {value!r}")
    return tuple(float(v) for v in arr)


def pose_matrix(xyz, rpy) -> np.ndarray:
    """4x4 homogeneous transform Trans(xyz) * Rz(yaw) * Ry(pitch) * Rx(roll) (URDF convention), m and rad."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    T = np.eye(4)
    T[:3, :3] = np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])
    T[:3, 3] = xyz
    return T


@dataclass
class IKOptions:
    """Multi-seed damped-least-squares IK for a camera pose.

    Each iteration solves dq = J^T (J J^T + damping^2 I)^-1 e for the task error e (position in m, axis or
    rotation error in rad, world-aligned), limits the step to `max_step_rad`, and clips q to the joint limits.
    """

    #: DLS damping lambda (unitless; the system is J J^T + lambda^2 I).
    damping: float = 1e-2
    #: Iterations per seed before giving up on that seed.
    max_iterations: int = 100
    #: Converged when the camera position error is below this (m).
    position_tolerance_m: float = 1e-3
    #: ... and the optical-axis (or full rotation) error is below this (rad).
    angle_tolerance_rad: float = 5e-3
    #: Largest joint step per iteration (rad), keeps DLS from jumping across the configuration space.
    max_step_rad: float = 0.5
    #: A seed is abandoned when its error has not improved by 0.1% in this many iterations.
    stall_iterations: int = 15
    #: Extra seeds drawn uniformly inside the joint limits after the caller's seeds and the paper's hints.
    n_random_seeds: int = 16
    #: Seed of the random generator for those seeds (deterministic IK for the same inputs).
    random_seed: int = 0

    def __post_init__(self) -> None:
        if not self.damping > 0:
            raise ValueError(f"damping: must be > 0, got {self.damping}")
        if self.max_iterations < 1:
            raise ValueError(f"max_iterations: must be >= 1, got {self.max_iterations}")
        if not self.position_tolerance_m > 0:
            raise ValueError(f"position_tolerance_m: must be > 0, got {self.position_tolerance_m}")
        if not self.angle_tolerance_rad > 0:
            raise ValueError(f"angle_tolerance_rad: must be > 0, got {self.angle_tolerance_rad}")
        if not self.max_step_rad > 0:
            raise ValueError(f"max_step_rad: must be > 0, got {self.max_step_rad}")
        if self.stall_iterations < 1:
            raise ValueError(f"stall_iterations: must be >= 1, got {self.stall_iterations}")
        if self.n_random_seeds < 0:
            raise ValueError(f"n_random_seeds: must be >= 0, got {self.n_random_seeds}")


@dataclass
class CollisionOptions:
    """Options of the collision model."""

    #: Clearance required between the robot and map voxels, the base boxes and the ground (m).
    margin_m: float = 0.01
    #: Clearance required between non-adjacent robot links (m).
    self_margin_m: float = 0.0
    #: Use the unknown voxels a caller passes to set_obstacles(unknown_centers=...) as obstacles (the caller
    #: decides whether to pass them; false makes the model ignore them).
    include_unknown: bool = True
    #: Spacing of the covering spheres along each capsule axis (m).
    sample_spacing_m: float = 0.02
    #: Treat a camera position outside RobotConfig's workspace box as a collision (a safety limit).
    enforce_workspace: bool = True
    #: Largest joint step (rad, max-norm) between configurations checked along a joint-space segment.
    segment_resolution_rad: float = 0.02

    def __post_init__(self) -> None:
        if self.margin_m < 0:
            raise ValueError(f"margin_m: must be >= 0, got {self.margin_m}")
        if self.self_margin_m < 0:
            raise ValueError(f"self_margin_m: must be >= 0, got {self.self_margin_m}")
        if not self.sample_spacing_m > 0:
            raise ValueError(f"sample_spacing_m: must be > 0, got {self.sample_spacing_m}")
        if not self.segment_resolution_rad > 0:
            raise ValueError(f"segment_resolution_rad: must be > 0, got {self.segment_resolution_rad}")


@dataclass
class MotionOptions:
    """Options of the joint-space motion planner (TOML section `[robot.motion]`)."""

    #: Fraction of the joint velocity limits used (the paper's MoveIt setup used 0.8).
    velocity_scale: float = 0.8
    #: Fraction of the joint acceleration limits used.
    acceleration_scale: float = 0.8
    #: Fraction of the joint jerk limits used.
    jerk_scale: float = 1.0
    #: Sampling period of the returned trajectory (s); the arm driver streams at 100-250 Hz.
    dt_s: float = 0.01
    #: RRTConnect stops after this many iterations (an iteration limit, not a time limit, so the outcome
    #: does not depend on the machine's speed or load: same seed, same path).
    rrt_max_iterations: int = 3000
    #: Optional wall-clock cap of RRTConnect (s) on top of the iteration limit; None = none (deterministic).
    planning_time_s: float | None = None
    #: Wall-clock budget of OMPL's path simplification (s); 0 = skip it (the default: its outcome depends on
    #: time; the seeded random shortcutting below shortens the path instead).
    simplify_time_s: float = 0.0
    #: RRTConnect extension range (rad, Euclidean in joint space); 0 = OMPL's default (20% of the extent).
    rrt_range_rad: float = 0.0
    #: Try the straight joint-space segment first.
    try_straight_first: bool = True
    #: Before RRTConnect, try this many two-piece paths through random via points around the midpoint
    #: (cheap with the compiled segment check; 0 disables).
    n_via_points: int = 48
    #: Standard deviation of the via points around the midpoint (rad).
    via_point_sigma_rad: float = 0.6
    #: Random shortcutting attempts on the final waypoint path (0 disables).
    shortcut_iterations: int = 60
    #: If the start configuration touches map voxels (and nothing else), plan as if the voxels it touches
    #: were free, so the arm can back out of spurious or unknown voxels around itself instead of being stuck.
    escape_start_collision: bool = True
    #: Seed of OMPL's random generator and of the via points and shortcutting (None: unseeded). OMPL takes
    #: its seed once per process; blightscout runs one inspection per process (the CLI, the experiment's
    #: spawned workers), so each run has its own OMPL generator, seeded alike.
    random_seed: int | None = 0

    def __post_init__(self) -> None:
        for name in ("velocity_scale", "acceleration_scale", "jerk_scale"):
            v = getattr(self, name)
            if not 0.0 < v <= 1.0:
                raise ValueError(f"{name}: must be in (0, 1], got {v}")
        if not 0.0 < self.dt_s <= 0.1:
            raise ValueError(f"dt_s: must be in (0, 0.1], got {self.dt_s}")
        if not (isinstance(self.rrt_max_iterations, int) and self.rrt_max_iterations >= 1):
            raise ValueError(f"rrt_max_iterations: must be an integer >= 1, got {self.rrt_max_iterations!r}")
        if self.planning_time_s is not None and not self.planning_time_s > 0:
            raise ValueError(f"planning_time_s: must be None or > 0, got {self.planning_time_s}")
        if self.simplify_time_s < 0:
            raise ValueError(f"simplify_time_s: must be >= 0, got {self.simplify_time_s}")
        if self.rrt_range_rad < 0:
            raise ValueError(f"rrt_range_rad: must be >= 0, got {self.rrt_range_rad}")
        if self.n_via_points < 0:
            raise ValueError(f"n_via_points: must be >= 0, got {self.n_via_points}")
        if not self.via_point_sigma_rad > 0:
            raise ValueError(f"via_point_sigma_rad: must be > 0, got {self.via_point_sigma_rad}")
        if self.shortcut_iterations < 0:
            raise ValueError(f"shortcut_iterations: must be >= 0, got {self.shortcut_iterations}")


#: Flange -> left optical frame of the paper's camera rig (UPSTREAM.md §5.4, composed from the URDF chain):
#: identity rotation, translation (-0.0300, -0.0553, 0.1162) m.
DEFAULT_CAMERA_MOUNT_XYZ_M = (-0.02999871, -0.05530762, 0.11621929)


@dataclass
class ReachabilityOptions:
    """Options of the reachability map (robot_model.reachability; TOML section `[workspace]`)."""

    #: Voxel edge (m); the paper's code used 0.04.
    voxel_size_m: float = 0.04
    #: Number of quantized optical-axis directions (Fibonacci lattice on the sphere), 1..1024.
    n_directions: int = 64
    #: Joint configurations sampled for the map; the paper reports ~1e6 (its code used 1e7).
    n_samples: int = 1_000_000
    #: Random generator seed (the map is reproducible).
    random_seed: int = 0
    #: Configurations per vectorized batch (memory ~ 200 bytes each).
    batch_size: int = 50_000
    #: Default query tolerance between the requested and a stored optical axis (deg). Query-time only.
    tolerance_deg: float = 15.0
    #: A query also accepts directions stored in voxels up to this many voxels away (per axis). Query-time.
    neighbor_voxels: int = 1

    def __post_init__(self) -> None:
        if not self.voxel_size_m > 0:
            raise ValueError(f"voxel_size_m: must be > 0, got {self.voxel_size_m}")
        if not 1 <= self.n_directions <= 1024:
            raise ValueError(f"n_directions: must be in [1, 1024], got {self.n_directions}")
        if self.n_samples < 1:
            raise ValueError(f"n_samples: must be >= 1, got {self.n_samples}")
        if self.batch_size < 1:
            raise ValueError(f"batch_size: must be >= 1, got {self.batch_size}")
        if not 0 <= self.tolerance_deg <= 180:
            raise ValueError(f"tolerance_deg: must be in [0, 180], got {self.tolerance_deg}")
        if not 0 <= self.neighbor_voxels <= 3:
            raise ValueError(f"neighbor_voxels: must be in [0, 3], got {self.neighbor_voxels}")


@dataclass
class RobotConfig:
    """Robot description options: where the arm sits on the base, where the camera sits on the flange,
    the workspace box for the camera, the base/riser collision boxes and the IK options."""

    #: Arm base (`link_base`) in the base footprint frame: xyz (m) and rpy (rad). Paper's robot (UPSTREAM §5.3).
    base_mount_xyz_m: tuple[float, float, float] = (0.0, -0.095, 0.70628)
    base_mount_rpy_rad: tuple[float, float, float] = (0.0, 0.0, -math.pi / 2)
    #: Left camera optical frame in the flange frame: xyz (m), rpy (rad). Default: UPSTREAM §5.4.
    camera_mount_xyz_m: tuple[float, float, float] = DEFAULT_CAMERA_MOUNT_XYZ_M
    camera_mount_rpy_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    #: The hand-eye verdict `blightscout calib handeye` wrote beside the mount: "" (the mount was not written by
    #: it: the nominal one or typed in), "passed", or "FORCED despite a failed quality gate: <problems>" (written
    #: with --force). `doctor` fails and `inspect` warns on a FORCED mount (calib.handeye.forced_mount).
    camera_mount_quality: str = ""
    #: Stereo baseline along the left optical x axis (m); places the right optical frame (UPSTREAM §5.4).
    stereo_baseline_m: float = 0.06
    #: Axis-aligned box (footprint frame, m) the camera position must stay in; IK refuses targets outside.
    workspace_min_m: tuple[float, float, float] = (-1.2, -2.0, 0.05)
    workspace_max_m: tuple[float, float, float] = (1.2, 0.8, 2.3)
    #: Mobile base collision box (footprint frame): centre and full size (m). Husky-sized (0.99 x 0.67 m).
    mobile_base_center_m: tuple[float, float, float] = (0.0, 0.0, 0.2)
    mobile_base_size_m: tuple[float, float, float] = (0.99, 0.67, 0.36)
    #: Riser column carrying the arm (footprint frame): centre and full size (m), from the deck to the arm base.
    riser_center_m: tuple[float, float, float] = (0.0, -0.095, 0.53)
    riser_size_m: tuple[float, float, float] = (0.20, 0.20, 0.34)
    #: Ground plane height in the footprint frame (m); nothing may go below it.
    ground_z_m: float = 0.0
    #: Camera roll about its optical axis: None = free (5-DoF task: position + optical axis); a number =
    #: the camera's image "down" (+y) must be within this many degrees of the world's down direction
    #: projected onto the image plane (6-DoF task with the upright roll as target).
    camera_roll_tolerance_deg: float | None = None
    ik: IKOptions = field(default_factory=IKOptions)
    collision: CollisionOptions = field(default_factory=CollisionOptions)
    motion: MotionOptions = field(default_factory=MotionOptions)

    def __post_init__(self) -> None:
        self.base_mount_xyz_m = _vec("base_mount_xyz_m", self.base_mount_xyz_m, 3)
        self.base_mount_rpy_rad = _vec("base_mount_rpy_rad", self.base_mount_rpy_rad, 3)
        self.camera_mount_xyz_m = _vec("camera_mount_xyz_m", self.camera_mount_xyz_m, 3)
        self.camera_mount_rpy_rad = _vec("camera_mount_rpy_rad", self.camera_mount_rpy_rad, 3)
        self.workspace_min_m = _vec("workspace_min_m", self.workspace_min_m, 3)
        self.workspace_max_m = _vec("workspace_max_m", self.workspace_max_m, 3)
        if any(a >= b for a, b in zip(self.workspace_min_m, self.workspace_max_m)):
            raise ValueError(f"workspace_min_m: must be < workspace_max_m per axis, got "
                             f"{self.workspace_min_m} vs {self.workspace_max_m}")
        for name in ("mobile_base_center_m", "mobile_base_size_m", "riser_center_m", "riser_size_m"):
            setattr(self, name, _vec(name, getattr(self, name), 3))
        for name in ("mobile_base_size_m", "riser_size_m"):
            if any(v <= 0 for v in getattr(self, name)):
                raise ValueError(f"{name}: must be > 0 per axis, got {getattr(self, name)}")
        if not self.stereo_baseline_m > 0:
            raise ValueError(f"stereo_baseline_m: must be > 0, got {self.stereo_baseline_m}")
        if self.camera_roll_tolerance_deg is not None and not 0 <= self.camera_roll_tolerance_deg <= 180:
            raise ValueError(f"camera_roll_tolerance_deg: must be None or in [0, 180], got "
                             f"{self.camera_roll_tolerance_deg}")
        for name, cls in (("ik", IKOptions), ("collision", CollisionOptions), ("motion", MotionOptions)):
            if isinstance(getattr(self, name), dict):
                setattr(self, name, cls(**getattr(self, name)))

    @property
    def T_footprint_armbase(self) -> np.ndarray:
        """4x4 pose of the arm base frame in the footprint (map) frame."""
        return pose_matrix(self.base_mount_xyz_m, self.base_mount_rpy_rad)

    @property
    def T_flange_camera(self) -> np.ndarray:
        """4x4 pose of the left optical frame in the flange frame."""
        return pose_matrix(self.camera_mount_xyz_m, self.camera_mount_rpy_rad)

    def in_workspace(self, position_m) -> bool:
        """True if a footprint-frame position (3,) lies inside the workspace box."""
        p = np.asarray(position_m, dtype=float)
        return bool(np.all(p >= self.workspace_min_m) and np.all(p <= self.workspace_max_m))
