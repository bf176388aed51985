"""Exact synthetic rectified stereo pairs of a fronto-parallel scene, for the perception tests.

Scene (left camera optical frame, z forward, x right, y down): a textured background plane at z_back_m,
a textured box face (rectangle) at z_box_m and a thin vertical rod (width rod_width_m) at z_rod_m.
Each camera pixel is ray-cast against the planes, nearest hit wins, and the texture is looked up in
world (X, Y) coordinates of the hit surface, so occlusions and disparities are exact: d = f*B/Z.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass
class SyntheticScene:
    width: int = 640
    height: int = 480
    f_px: float = 770.0
    baseline_m: float = 0.06
    z_back_m: float = 0.85
    z_box_m: float = 0.45
    box_xy_m: tuple[float, float, float, float] = (-0.12, -0.08, 0.0, 0.06)  # x1, y1, x2, y2
    z_rod_m: float = 0.6
    rod_x_m: float = 0.08
    rod_width_m: float = 0.012
    seed: int = 0


def _texture(rng: np.random.Generator, size: int = 1024) -> np.ndarray:
    """Multi-scale random texture (uint8), like bark and leaves under a flash."""
    tex = np.zeros((size, size), np.float32)
    for cells, w in ((16, 0.5), (64, 0.8), (256, 1.0), (1024, 0.6)):
        layer = rng.random((cells, cells)).astype(np.float32)
        tex += w * cv2.resize(layer, (size, size), interpolation=cv2.INTER_CUBIC)
    tex -= tex.min()
    return (255 * tex / tex.max()).astype(np.float32)


def render_pair(s: SyntheticScene) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(left RGB uint8, right RGB uint8, true left depth float32 m). The right camera sits at x = +B."""
    r = render_scene(s)
    return r["left"], r["right"], r["depth_left"]


def render_scene(s: SyntheticScene) -> dict[str, np.ndarray]:
    """left, right (RGB uint8), depth_left (float32 m), surface_left / surface_right (int8: 0 background,
    1 box, 2 rod), X_left, Y_left (float64 m: left-camera-frame coordinates of each left pixel's hit point)."""
    rng = np.random.default_rng(s.seed)
    textures = [_texture(rng) for _ in range(3)]
    tex_scale = 2000.0  # texture px per metre of surface
    cx, cy = (s.width - 1) / 2.0, (s.height - 1) / 2.0
    u, v = np.meshgrid(np.arange(s.width, dtype=np.float64), np.arange(s.height, dtype=np.float64))
    out = []
    for cam_x in (0.0, s.baseline_m):
        depth = np.full(u.shape, s.z_back_m)
        surf = np.zeros(u.shape, np.int8)
        # box face
        X = (u - cx) * s.z_box_m / s.f_px + cam_x
        Y = (v - cy) * s.z_box_m / s.f_px
        x1, y1, x2, y2 = s.box_xy_m
        hit = (X >= x1) & (X < x2) & (Y >= y1) & (Y < y2) & (s.z_box_m < depth)
        depth[hit], surf[hit] = s.z_box_m, 1
        # rod
        X = (u - cx) * s.z_rod_m / s.f_px + cam_x
        hit = (np.abs(X - s.rod_x_m) < s.rod_width_m / 2) & (s.z_rod_m < depth)
        depth[hit], surf[hit] = s.z_rod_m, 2
        Xw = (u - cx) * depth / s.f_px + cam_x
        Yw = (v - cy) * depth / s.f_px
        img = np.zeros(u.shape, np.float32)
        for k, tex in enumerate(textures):
            mx = ((Xw + 0.25) * tex_scale).astype(np.float32)
            my = ((Yw + 0.25) * tex_scale).astype(np.float32)
            val = cv2.remap(tex, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
            img[surf == k] = val[surf == k]
        rgb = np.repeat(np.clip(img, 0, 255).astype(np.uint8)[..., None], 3, axis=2)
        out.append((rgb, depth.astype(np.float32), surf, Xw, Yw))
    (left, depth_left, surf, X, Y), right = out[0], out[1][0]
    return {"left": left, "right": right, "depth_left": depth_left, "surface_left": surf, "X_left": X,
            "Y_left": Y, "surface_right": out[1][2]}
