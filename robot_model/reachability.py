"""Reachability map of the camera: which optical-axis directions the arm can reach at each 4 cm voxel.

Built by sampling joint configurations uniformly inside the joint limits, keeping the collision-free ones
(self, base/riser, ground; the map is not known yet), and recording the left optical frame's position
(voxel key = floor(p / voxel_size_m), map frame) and its optical axis, quantized to the nearest of
`n_directions` fixed directions spread evenly on the unit sphere (a Fibonacci lattice). Each voxel keeps
a bitmask of the directions seen there.

Unlike the paper's code (flange position only, UPSTREAM §3.2), a query asks for a position *and* an
optical axis: `is_reachable(p, axis, tol_deg)` is true if the voxel of p or one of its neighbours within
`neighbor_voxels` (Chebyshev distance; the arm can shift the camera by a voxel) holds a direction whose
lattice point lies within tol_deg of the axis (the nearest lattice point always counts). It is a
prefilter for the planner, not a guarantee: IK and the collision check against the map decide.

Measured (1e6 samples, 64 directions, 4 cm): for 150 viewpoints 0.5 m in front of a tree, 140 had a
collision-free IK solution; the map with neighbor_voxels=1 and 15 deg accepted all 140 and 6 of the 10
others. Without the neighbourhood it accepted only 60 of the 140 (83 at 20 deg): 1e6 samples leave most
(voxel, direction) bins empty.

Files are `.npz` with the parameters inside; `load_or_build` keys a cache on a hash of them.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import time
import uuid
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path

import numpy as np

from robot_model import xarm6
from robot_model.collision import CollisionModel
from robot_model.config import CollisionOptions
from robot_model.config import ReachabilityOptions
from robot_model.config import RobotConfig
from robot_model.fast_fk import frame_poses_batch, joint_origin_matrices
from robot_model.geometry import ARM_CAPSULES
from robot_model.xarm6 import XARM6_LIMITS, JointLimits

FORMAT_VERSION = 1


class ReachabilityFileError(ValueError):
    """A reachability file is missing, unreadable or has the wrong format."""


def dilate_masks(masks: np.ndarray, r: int) -> np.ndarray:
    """OR of the direction bitmasks (nx, ny, nz, W) over each voxel's (2r+1)^3 neighbourhood (no wrap)."""
    if r <= 0:
        return masks
    out = masks.copy()
    nx, ny, nz = masks.shape[:3]
    for dx in range(-r, r + 1):
        for dy in range(-r, r + 1):
            for dz in range(-r, r + 1):
                if dx == dy == dz == 0:
                    continue
                dst = out[max(dx, 0):nx + min(dx, 0), max(dy, 0):ny + min(dy, 0), max(dz, 0):nz + min(dz, 0)]
                src = masks[max(-dx, 0):nx + min(-dx, 0), max(-dy, 0):ny + min(-dy, 0),
                            max(-dz, 0):nz + min(-dz, 0)]
                dst |= src
    return out


def fibonacci_directions(n: int) -> np.ndarray:
    """(n, 3) unit vectors spread evenly over the sphere (Fibonacci lattice)."""
    i = np.arange(n, dtype=float)
    z = 1.0 - (2.0 * i + 1.0) / n
    r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    phi = i * math.pi * (3.0 - math.sqrt(5.0))
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


def _parameters(cfg: RobotConfig, options: ReachabilityOptions, limits: JointLimits,
                collision: CollisionOptions) -> dict:
    """Everything the map depends on (the cache key)."""
    return {
        "format_version": FORMAT_VERSION,
        "base_mount_xyz_m": list(cfg.base_mount_xyz_m), "base_mount_rpy_rad": list(cfg.base_mount_rpy_rad),
        "camera_mount_xyz_m": list(cfg.camera_mount_xyz_m), "camera_mount_rpy_rad": list(cfg.camera_mount_rpy_rad),
        "workspace_min_m": list(cfg.workspace_min_m), "workspace_max_m": list(cfg.workspace_max_m),
        "mobile_base_center_m": list(cfg.mobile_base_center_m), "mobile_base_size_m": list(cfg.mobile_base_size_m),
        "riser_center_m": list(cfg.riser_center_m), "riser_size_m": list(cfg.riser_size_m),
        "ground_z_m": cfg.ground_z_m,
        "joint_lower": limits.lower.tolist(), "joint_upper": limits.upper.tolist(),
        "joint_origins": [list(map(list, o)) for o in xarm6.JOINT_ORIGINS],
        "capsules": [[c.name, c.link, list(c.a), list(c.b), c.radius_m] for c in ARM_CAPSULES],
        "collision_margin_m": collision.margin_m, "self_margin_m": collision.self_margin_m,
        "sample_spacing_m": collision.sample_spacing_m, "enforce_workspace": collision.enforce_workspace,
        "voxel_size_m": options.voxel_size_m, "n_directions": options.n_directions,
        "n_samples": options.n_samples, "random_seed": options.random_seed,
    }


def parameters_hash(params: dict) -> str:
    """A short stable hash of a parameter dict (the cache key)."""
    return hashlib.sha256(json.dumps(params, sort_keys=True).encode()).hexdigest()[:16]


class ReachabilityMap:
    """Voxel grid (map frame) of reachable camera optical-axis directions. Build with `build`, or `load`."""

    def __init__(self, voxel_size_m: float, grid_min_index: np.ndarray, masks: np.ndarray,
                 directions: np.ndarray, parameters: dict, stats: dict | None = None,
                 tolerance_deg: float = 15.0, neighbor_voxels: int = 1):
        self.voxel_size_m = float(voxel_size_m)
        self.grid_min_index = np.asarray(grid_min_index, dtype=np.int64)  # voxel key of grid cell (0,0,0)
        self.masks = masks  # (nx, ny, nz, W) uint64 bitmasks over directions
        self.directions = np.asarray(directions, dtype=float)
        self.parameters = parameters
        self.stats = stats or {}
        self.tolerance_deg = float(tolerance_deg)
        self.set_neighbor_voxels(neighbor_voxels)

    def set_neighbor_voxels(self, r: int) -> None:
        """Set the query neighbourhood (voxels per axis) and rebuild the dilated query masks."""
        self.neighbor_voxels = int(r)
        self._query_masks = dilate_masks(self.masks, self.neighbor_voxels)

    # ---------------------------------------------------------------- building
    @classmethod
    def build(cls, cfg: RobotConfig | None = None, options: ReachabilityOptions | None = None,
              limits: JointLimits = XARM6_LIMITS, collision_options: CollisionOptions | None = None,
              progress: Callable[[int, int], None] | None = None) -> "ReachabilityMap":
        """Sample options.n_samples configurations and record the collision-free camera poses.

        progress(done_samples, total_samples) is called after every batch.
        """
        cfg = cfg or RobotConfig()
        options = options or ReachabilityOptions()
        collision_options = collision_options or cfg.collision
        t0 = time.perf_counter()
        collision = CollisionModel(cfg, collision_options, limits)
        D = fibonacci_directions(options.n_directions)
        W = (options.n_directions + 63) // 64
        vox = options.voxel_size_m
        kmin = np.floor(np.asarray(cfg.workspace_min_m) / vox).astype(np.int64)
        kmax = np.floor(np.asarray(cfg.workspace_max_m) / vox).astype(np.int64)
        shape = tuple(int(v) for v in (kmax - kmin + 1))
        flat = np.zeros((int(np.prod(shape)), W), np.uint64)
        T_base = np.ascontiguousarray(cfg.T_footprint_armbase)
        origins = np.ascontiguousarray(joint_origin_matrices())
        T_cam = np.ascontiguousarray(cfg.T_flange_camera)
        rng = np.random.default_rng(options.random_seed)
        n_valid = n_inside = 0
        done = 0
        while done < options.n_samples:
            b = min(options.batch_size, options.n_samples - done)
            Q = rng.uniform(limits.lower, limits.upper, size=(b, xarm6.N_JOINTS))
            free = ~collision.in_collision_batch(Q)
            Qf = np.ascontiguousarray(Q[free])
            n_valid += Qf.shape[0]
            if Qf.shape[0]:
                T = frame_poses_batch(Qf, T_base, origins, T_cam)
                key = np.floor(T[:, :3, 3] / vox).astype(np.int64) - kmin
                inside = np.all((key >= 0) & (key < np.array(shape)), axis=1)
                key, axis = key[inside], T[inside, :3, 2]
                n_inside += key.shape[0]
                d = np.argmax(axis @ D.T, axis=1)
                lin = np.ravel_multi_index(key.T, shape)
                word = d // 64
                bit = np.left_shift(np.uint64(1), (d % 64).astype(np.uint64))
                np.bitwise_or.at(flat, (lin, word), bit)
            done += b
            if progress is not None:
                progress(done, options.n_samples)
        stats = {"n_samples": int(options.n_samples), "n_collision_free": int(n_valid),
                 "n_in_workspace": int(n_inside), "build_time_s": time.perf_counter() - t0}
        params = _parameters(cfg, options, limits, collision_options)
        m = cls(vox, kmin, flat.reshape(*shape, W), D, params, stats, options.tolerance_deg,
                options.neighbor_voxels)
        m.stats["n_reachable_voxels"] = m.n_reachable_voxels
        return m

    def __repr__(self) -> str:
        return (f"ReachabilityMap({self.n_reachable_voxels} voxels of {self.voxel_size_m} m x "
                f"{len(self.directions)} directions, {self.stats.get('n_samples', '?')} samples, "
                f"hash {self.parameters_hash})")

    def describe(self) -> str:
        """A few lines for `blightscout workspace info`: parameters, statistics, bounding sphere."""
        c, r = self.bounding_sphere()
        bits = sum(bin(int(w)).count("1") for w in self.masks[np.any(self.masks != 0, axis=-1)].ravel())
        lines = [repr(self),
                 f"samples: {self.stats.get('n_samples')}, collision-free: {self.stats.get('n_collision_free')}, "
                 f"build time: {self.stats.get('build_time_s', float('nan')):.1f} s",
                 f"(voxel, direction) pairs: {bits}; default query tolerance {self.tolerance_deg} deg, "
                 f"neighbourhood {self.neighbor_voxels} voxel(s)",
                 f"bounding sphere: centre {np.round(c, 3).tolist()} m, radius {r:.3f} m",
                 f"base mount: {self.parameters.get('base_mount_xyz_m')} rpy {self.parameters.get('base_mount_rpy_rad')}"]
        return "\n".join(lines)

    # ---------------------------------------------------------------- persistence
    @property
    def parameters_hash(self) -> str:
        return parameters_hash(self.parameters)

    def save(self, path) -> Path:
        """Write the map (non-empty voxels only) and its parameters to an .npz file."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        nz = np.any(self.masks != 0, axis=-1)
        keys = np.argwhere(nz).astype(np.int32)
        # a temp name of this writer's own, renamed at the end: two processes building the same cached map at
        # once (parallel runs or tests sharing a cache dir) never write into one file, and a reader sees
        # either no map or a whole one
        tmp = path.with_name(f"{path.name}.{os.getpid()}.{uuid.uuid4().hex[:12]}.tmp.npz")
        try:
            self._write_npz(tmp, keys, nz)
            os.replace(tmp, path)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        return path

    def _write_npz(self, tmp: Path, keys: np.ndarray, nz: np.ndarray) -> None:
        np.savez_compressed(
            tmp, format_version=np.int64(FORMAT_VERSION), voxel_size_m=np.float64(self.voxel_size_m),
            grid_min_index=self.grid_min_index, grid_shape=np.array(self.masks.shape[:3], np.int64),
            keys=keys, masks=self.masks[nz], directions=self.directions,
            tolerance_deg=np.float64(self.tolerance_deg), neighbor_voxels=np.int64(self.neighbor_voxels),
            parameters=np.array(json.dumps(self.parameters, sort_keys=True)),
            stats=np.array(json.dumps(self.stats, sort_keys=True)))

    @classmethod
    def load(cls, path) -> "ReachabilityMap":
        """Read a map written by `save`. Raises ReachabilityFileError naming the file on any problem."""
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as z:
                version = int(z["format_version"])
                if version != FORMAT_VERSION:
                    raise ReachabilityFileError(
                        f"{path}: format_version {version}, expected {FORMAT_VERSION}; rebuild it with "
                        f"`blightscout workspace build`")
                shape = tuple(int(v) for v in z["grid_shape"])
                keys, masks_nz = z["keys"], z["masks"]
                masks = np.zeros((*shape, masks_nz.shape[1]), np.uint64)
                masks[keys[:, 0], keys[:, 1], keys[:, 2]] = masks_nz
                return cls(float(z["voxel_size_m"]), z["grid_min_index"], masks, z["directions"],
                           json.loads(str(z["parameters"])), json.loads(str(z["stats"])),
                           float(z["tolerance_deg"]), int(z["neighbor_voxels"]))
        except FileNotFoundError:
            raise ReachabilityFileError(f"{path}: no such reachability file; build it with "
                                        f"`blightscout workspace build`") from None
        except KeyError as e:
            raise ReachabilityFileError(f"{path}: missing key {e} (not a reachability map)") from None
        except (OSError, ValueError) as e:
            if isinstance(e, ReachabilityFileError):
                raise
            raise ReachabilityFileError(f"{path}: unreadable reachability map: {e}") from None

    # ---------------------------------------------------------------- queries
    @property
    def n_reachable_voxels(self) -> int:
        return int(np.count_nonzero(np.any(self.masks != 0, axis=-1)))

    def _cells(self, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        key = np.floor(P / self.voxel_size_m).astype(np.int64) - self.grid_min_index
        inside = np.all((key >= 0) & (key < np.array(self.masks.shape[:3])), axis=1)
        return key, inside

    def _query_mask(self, axes: np.ndarray, tol_deg: float) -> np.ndarray:
        """(M, W) bitmask of the lattice directions within tol_deg of each axis (nearest always included)."""
        dots = axes @ self.directions.T
        sel = dots >= math.cos(math.radians(tol_deg))
        sel[np.arange(len(axes)), np.argmax(dots, axis=1)] = True
        W = self.masks.shape[-1]
        pad = np.zeros((len(axes), W * 64), bool)
        pad[:, : sel.shape[1]] = sel
        weights = np.left_shift(np.uint64(1), np.arange(64, dtype=np.uint64))
        return (pad.reshape(len(axes), W, 64).astype(np.uint64) * weights).sum(axis=-1, dtype=np.uint64)

    def is_reachable_batch(self, positions, optical_axes=None, tol_deg: float | None = None) -> np.ndarray:
        """(M,) bool for camera positions (M, 3) (map frame, m) and optical axes (M, 3); axes None = any."""
        P = np.asarray(positions, dtype=float).reshape(-1, 3)
        key, inside = self._cells(P)
        out = np.zeros(len(P), bool)
        if not np.any(inside):
            return out
        cell = self._query_masks[key[inside, 0], key[inside, 1], key[inside, 2]]
        if optical_axes is None:
            out[inside] = np.any(cell != 0, axis=-1)
            return out
        A = np.asarray(optical_axes, dtype=float).reshape(-1, 3)
        A = A / np.linalg.norm(A, axis=1, keepdims=True)
        q = self._query_mask(A[inside], self.tolerance_deg if tol_deg is None else tol_deg)
        out[inside] = np.any((cell & q) != 0, axis=-1)
        return out

    def is_reachable(self, position, optical_axis=None, tol_deg: float | None = None) -> bool:
        """True if the camera can reach `position` (map frame, m) looking within tol_deg of `optical_axis`.

        optical_axis None: any direction. tol_deg None: the map's default (ReachabilityOptions.tolerance_deg).
        """
        axes = None if optical_axis is None else np.asarray(optical_axis, dtype=float).reshape(1, 3)
        return bool(self.is_reachable_batch(np.asarray(position, float).reshape(1, 3), axes, tol_deg)[0])

    def reachable_directions(self, position, include_neighbors: bool = True) -> np.ndarray:
        """(K, 3) lattice directions recorded in the voxel of `position` (map frame), with those of its
        query neighbourhood unless include_neighbors is false."""
        key, inside = self._cells(np.asarray(position, float).reshape(1, 3))
        if not inside[0]:
            return np.zeros((0, 3))
        grid = self._query_masks if include_neighbors else self.masks
        m = grid[key[0, 0], key[0, 1], key[0, 2]]
        bits = [(int(m[i // 64]) >> (i % 64)) & 1 for i in range(len(self.directions))]
        return self.directions[np.array(bits, bool)]

    def reachable_voxel_centers(self) -> np.ndarray:
        """(K, 3) centres (map frame, m) of the voxels with any reachable direction."""
        idx = np.argwhere(np.any(self.masks != 0, axis=-1))
        return (idx + self.grid_min_index + 0.5) * self.voxel_size_m

    def bounding_sphere(self) -> tuple[np.ndarray, float]:
        """(centre (3,), radius m): mean of the reachable voxel centres and the largest distance to one."""
        c = self.reachable_voxel_centers()
        if len(c) == 0:
            return np.zeros(3), 0.0
        m = c.mean(axis=0)
        return m, float(np.max(np.linalg.norm(c - m, axis=1)))


def build_reachability_map(cfg: RobotConfig | None = None, n_samples: int | None = None, out_path=None,
                           progress: Callable[[int, int], None] | None = None,
                           options: ReachabilityOptions | None = None) -> ReachabilityMap:
    """Build a reachability map (for `blightscout workspace build`) and save it to out_path if given."""
    options = options or ReachabilityOptions()
    if n_samples is not None:
        options = ReachabilityOptions(**{**asdict(options), "n_samples": int(n_samples)})
    m = ReachabilityMap.build(cfg, options, progress=progress)
    if out_path is not None:
        m.save(out_path)
    return m


def cache_path(cache_dir, cfg: RobotConfig | None = None, options: ReachabilityOptions | None = None,
               limits: JointLimits = XARM6_LIMITS, collision_options: CollisionOptions | None = None) -> Path:
    """Path of the cached map for these parameters: <cache_dir>/reachability_<hash>.npz."""
    cfg = cfg or RobotConfig()
    params = _parameters(cfg, options or ReachabilityOptions(), limits, collision_options or cfg.collision)
    return Path(cache_dir) / f"reachability_{parameters_hash(params)}.npz"


def load_or_build(cache_dir, cfg: RobotConfig | None = None, options: ReachabilityOptions | None = None,
                  progress: Callable[[int, int], None] | None = None) -> ReachabilityMap:
    """The cached map for these parameters, building and caching it first if it is not there."""
    options = options or ReachabilityOptions()
    path = cache_path(cache_dir, cfg, options)
    if path.exists():
        m = ReachabilityMap.load(path)
        m.tolerance_deg = options.tolerance_deg  # query-time options are not part of the cache key
        if m.neighbor_voxels != options.neighbor_voxels:
            m.set_neighbor_voxels(options.neighbor_voxels)
        return m
    m = ReachabilityMap.build(cfg, options, progress=progress)
    m.save(path)
    return m
