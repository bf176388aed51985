"""The planning camera and the ray patterns information gain is averaged over.

The paper's code plans with a virtual pinhole camera of HFOV 45 deg, VFOV 35 deg and a 448x224 image
(UPSTREAM.md §2.1 item 6): fx = (w/2) / tan(HFOV/2), fy = (h/2) / tan(VFOV/2), principal point at the image
centre ((w-1)/2, (h-1)/2). Its ray pattern (§2.4 item 7) takes a pixel stride s = floor(sqrt(w h / n)) with
n = 25 "rays" and casts one ray through every pixel (u, v) with u = 0, s, 2s, ... < w and v = 0, s, ... < h:
32 rays for 448x224, not 25, and not centred. The ``centered`` pattern is a denser, centred alternative.

Rays are unit vectors in the optical frame (z forward, x right, y down):
d = normalize(((u - cx)/fx, (v - cy)/fy, 1)).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

RAY_PATTERNS = ("paper", "centered")


@dataclass(frozen=True)
class PlanningCameraOptions:
    """Virtual pinhole camera the planner reasons with (not the real camera's calibration).

    Fields:
        hfov_deg: horizontal field of view, degrees (paper 45).
        vfov_deg: vertical field of view, degrees (paper 35).
        width_px: virtual image width, pixels (paper 448).
        height_px: virtual image height, pixels (paper 224).
    """

    hfov_deg: float = 45.0
    vfov_deg: float = 35.0
    width_px: int = 448
    height_px: int = 224

    def __post_init__(self) -> None:
        for name in ("hfov_deg", "vfov_deg"):
            v = getattr(self, name)
            if not 0.0 < v < 180.0:
                raise ValueError(f"{name}: must be in (0, 180) degrees, got {v}")
        for name in ("width_px", "height_px"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 1:
                raise ValueError(f"{name}: must be an integer >= 1, got {v!r}")

    @property
    def fx(self) -> float:
        return (self.width_px / 2.0) / math.tan(math.radians(self.hfov_deg) / 2.0)

    @property
    def fy(self) -> float:
        return (self.height_px / 2.0) / math.tan(math.radians(self.vfov_deg) / 2.0)

    @property
    def cx(self) -> float:
        return (self.width_px - 1) / 2.0

    @property
    def cy(self) -> float:
        return (self.height_px - 1) / 2.0


@dataclass(frozen=True)
class RayPatternOptions:
    """Which pixels information-gain rays are cast through.

    Fields:
        pattern: "paper" (stride grid from pixel 0, the paper's code) or "centered" (grid_u x grid_v rays
            through the centres of equal image cells).
        num_rays: the paper's nominal ray count n; stride = floor(sqrt(w h / n)) (25 gives 32 rays).
        grid_u: rays across the image for "centered".
        grid_v: rays down the image for "centered".
    """

    pattern: str = "paper"
    num_rays: int = 25
    grid_u: int = 16
    grid_v: int = 8

    def __post_init__(self) -> None:
        if self.pattern not in RAY_PATTERNS:
            raise ValueError(f"pattern: must be one of {RAY_PATTERNS}, got {self.pattern!r}")
        for name in ("num_rays", "grid_u", "grid_v"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 1:
                raise ValueError(f"{name}: must be an integer >= 1, got {v!r}")


def ray_pixels(camera: PlanningCameraOptions, rays: RayPatternOptions) -> np.ndarray:
    """Pixel coordinates (R, 2) as (u, v) of the pattern's rays, row-major (v outer, u inner)."""
    w, h = camera.width_px, camera.height_px
    if rays.pattern == "paper":
        stride = max(1, int(math.floor(math.sqrt(w * h / rays.num_rays))))
        us = np.arange(0, w, stride, dtype=np.float64)
        vs = np.arange(0, h, stride, dtype=np.float64)
    else:
        us = (np.arange(rays.grid_u) + 0.5) * (w / rays.grid_u) - 0.5
        vs = (np.arange(rays.grid_v) + 0.5) * (h / rays.grid_v) - 0.5
    vv, uu = np.meshgrid(vs, us, indexing="ij")
    return np.stack([uu.ravel(), vv.ravel()], axis=1)


def ray_directions_cam(camera: PlanningCameraOptions, rays: RayPatternOptions) -> np.ndarray:
    """Unit ray directions (R, 3) in the optical frame: normalize(((u-cx)/fx, (v-cy)/fy, 1))."""
    px = ray_pixels(camera, rays)
    d = np.stack([(px[:, 0] - camera.cx) / camera.fx, (px[:, 1] - camera.cy) / camera.fy,
                  np.ones(len(px))], axis=1)
    return d / np.linalg.norm(d, axis=1, keepdims=True)
