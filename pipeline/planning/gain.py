"""Information gain of candidate views by ray casting through the semantic occupancy map.

For a candidate pose v the planner casts the rays of a pattern R (pipeline.planning.rays) from the camera
origin and marches each ray through the map with a step equal to the map resolution (the paper's code:
samples t = i * 0.04 m, i = 0 .. 21, i.e. 22 samples to 0.84 m; samples before the ray enters the ROI are
ignored, the ray stops when it leaves the ROI or at the first occupied voxel). The map's
`cast_rays(origins, directions, max_range_m, step_m)` does the marching and returns, per ray, the number
of unknown samples U_r and the first occupied hit (with its semantic confidence c_r).

* volumetric (UPSTREAM.md §2.4 item 7):  IG(v) = (1/|R|) sum_r U_r
* semantic (§2.5):  IG_sem(v) = (1/|R|) sum_r [(1 - beta) U_r + beta * hit_r * (1 - clip(c_r, 0, 1))]
  (the paper's S_r sums over occupied samples, but its rays stop at the first, so S_r has one term)
* utility (§2.4 item 8):  U(v) = IG(v) - alpha * ||p_now - p_v||  (positions only, metres)

All candidates' rays go to the map in one batched call.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from pipeline.planning.rays import PlanningCameraOptions, RayPatternOptions, ray_directions_cam

GAIN_KINDS = ("volumetric", "semantic")


class RayCastResultLike(Protocol):
    unknown_count: np.ndarray
    hit: np.ndarray
    hit_confidence: np.ndarray


class RayCastingMap(Protocol):
    """What gain computation needs from the map (SemanticOccupancyGrid satisfies it)."""

    def cast_rays(self, origins: np.ndarray, directions: np.ndarray, max_range_m: float,
                  step_m: float) -> RayCastResultLike: ...


@dataclass(frozen=True)
class GainOptions:
    """Information-gain parameters (the paper's values by default).

    Fields:
        camera: the virtual planning camera (45 x 35 deg, 448 x 224).
        rays: the ray pattern ("paper": 32 off-centre rays).
        ray_step_m: sample spacing along a ray, metres (paper: the map resolution 0.04).
        ray_samples: samples per ray including t = 0 (paper 22: floor(0.9 / 0.04)); the last sample is at
            (ray_samples - 1) * ray_step_m = 0.84 m.
        beta: semantic weight in [0, 1] (paper 0.7).
        alpha: motion-cost weight per metre of camera travel (paper 0.1).
    """

    camera: PlanningCameraOptions = field(default_factory=PlanningCameraOptions)
    rays: RayPatternOptions = field(default_factory=RayPatternOptions)
    ray_step_m: float = 0.04
    ray_samples: int = 22
    beta: float = 0.7
    alpha: float = 0.1

    def __post_init__(self) -> None:
        if not self.ray_step_m > 0.0:
            raise ValueError(f"ray_step_m: must be > 0, got {self.ray_step_m}")
        if not isinstance(self.ray_samples, int) or self.ray_samples < 1:
            raise ValueError(f"ray_samples: must be an integer >= 1, got {self.ray_samples!r}")
        if not 0.0 <= self.beta <= 1.0:
            raise ValueError(f"beta: must be in [0, 1], got {self.beta}")
        if not self.alpha >= 0.0:
            raise ValueError(f"alpha: must be >= 0, got {self.alpha}")

    @property
    def max_range_m(self) -> float:
        """Distance of the last sample along a ray: (ray_samples - 1) * ray_step_m."""
        return (self.ray_samples - 1) * self.ray_step_m


@dataclass(frozen=True)
class GainResult:
    """Per-candidate gains (N,): volumetric (mean unknown samples per ray) and semantic."""

    volumetric: np.ndarray
    semantic: np.ndarray

    def of_kind(self, kind: str) -> np.ndarray:
        if kind == "volumetric":
            return self.volumetric
        if kind == "semantic":
            return self.semantic
        raise ValueError(f"gain kind: must be one of {GAIN_KINDS}, got {kind!r}")


class InformationGain:
    """Batched volumetric and semantic information gain of candidate poses against a map."""

    def __init__(self, options: GainOptions | None = None) -> None:
        self.options = options or GainOptions()
        self.rays_cam = ray_directions_cam(self.options.camera, self.options.rays)

    @property
    def num_rays(self) -> int:
        return int(len(self.rays_cam))

    def compute(self, grid: RayCastingMap, T_map_cam: np.ndarray) -> GainResult:
        """Gains of the N candidate poses T_map_cam (N,4,4) (or one (4,4)) in `grid`."""
        T = np.asarray(T_map_cam, dtype=np.float64)
        if T.ndim == 2:
            T = T[None]
        if T.ndim != 3 or T.shape[1:] != (4, 4):
            raise ValueError(f"T_map_cam: must be (N, 4, 4) or (4, 4), got {T.shape}")
        n, r = len(T), self.num_rays
        if n == 0:
            return GainResult(np.zeros(0), np.zeros(0))
        # (N,3,3) @ (3,R) -> (N,3,R) -> (N,R,3): world ray directions, candidate-major
        dirs = np.matmul(T[:, :3, :3], self.rays_cam.T).transpose(0, 2, 1).reshape(-1, 3)
        origins = np.repeat(T[:, :3, 3], r, axis=0)
        # The map samples t = 0, step, ... up to max_range inclusive; a hair of slack keeps the last one.
        res = grid.cast_rays(np.ascontiguousarray(origins), np.ascontiguousarray(dirs),
                             self.options.max_range_m + 1e-9, self.options.ray_step_m)
        unknown = np.asarray(res.unknown_count, dtype=np.float64).reshape(n, r)
        hit = np.asarray(res.hit, dtype=bool).reshape(n, r)
        conf = np.clip(np.nan_to_num(np.asarray(res.hit_confidence, dtype=np.float64), nan=0.0), 0.0, 1.0)
        conf = conf.reshape(n, r)
        beta = self.options.beta
        volumetric = unknown.mean(axis=1)
        semantic = ((1.0 - beta) * unknown + beta * np.where(hit, 1.0 - conf, 0.0)).mean(axis=1)
        return GainResult(volumetric, semantic)

    def utility(self, gain: np.ndarray, T_map_cam: np.ndarray, current_position: np.ndarray) -> np.ndarray:
        """U = gain - alpha * ||p_current - p_candidate|| for candidates T_map_cam (N,4,4)."""
        dist = np.linalg.norm(np.asarray(T_map_cam)[:, :3, 3] - np.asarray(current_position)[None], axis=1)
        return np.asarray(gain, dtype=np.float64) - self.options.alpha * dist
