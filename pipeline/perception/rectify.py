"""Rectification of raw stereo pairs straight to the processing resolution.

calib's `StereoModel.rectify_pair(left, right, size)` remaps at full resolution and then area-resizes: on the
2-core target that is ~50 ms per RGB image plus ~30 ms per resize. Here the raw image is first halved with
Gaussian pyramid steps (`cv2.pyrDown`, anti-aliased, ~2 ms) while the halved image is still at least the
processing size (so the remap never shrinks by 2x or more), then remapped once, bilinearly, with maps
built from the same calibration (K, D, R of each camera and the rectified P scaled to the processing
resolution, `StereoModel.rectified_projection`). The result obeys `StereoModel.rectified_intrinsics(width,
height)` exactly, like calib's path.

pyrDown's output pixel i is centred on source pixel 2i, so after k levels the raw intrinsics are
fx' = fx / 2^k, cx' = cx / 2^k (same for y); D is unchanged (it acts on normalized coordinates).
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

RECTIFY_METHODS = ("pyramid", "full")


@dataclass
class RectifiedPair:
    """left (RGB uint8) and right (grey uint8, or RGB when asked) at the processing resolution; left_full (RGB)
    at the full calibration resolution when requested, else None."""

    left: np.ndarray
    right: np.ndarray
    left_full: np.ndarray | None


class Rectifier:
    """Raw pair -> rectified pair at `size = (width, height)` with `method` "pyramid" (default, fast) or
    "full" (calib's StereoModel.rectify_pair: full-resolution remap, then area resize)."""

    def __init__(self, stereo_model, width: int, height: int, method: str = "pyramid"):
        if method not in RECTIFY_METHODS:
            raise ValueError(f"rectify_method: must be one of {RECTIFY_METHODS}, got {method!r}")
        self.stereo_model = stereo_model
        self.size = (int(width), int(height))
        self.method = method
        full_w, full_h = stereo_model.left.width, stereo_model.left.height
        self.levels = 0
        while (full_w >> (self.levels + 1)) >= self.size[0] and (full_h >> (self.levels + 1)) >= self.size[1]:
            self.levels += 1
        self._maps = {}
        if method == "pyramid":
            for which, info in (("left", stereo_model.left), ("right", stereo_model.right)):
                K = np.array(info.K, dtype=np.float64)
                K[:2] /= 2 ** self.levels
                P = stereo_model.rectified_projection(which, *self.size)[:3, :3]
                if info.distortion_model == "equidistant":
                    maps = cv2.fisheye.initUndistortRectifyMap(K, info.D, info.R, P, self.size, cv2.CV_16SC2)
                else:
                    maps = cv2.initUndistortRectifyMap(K, info.D, info.R, P, self.size, cv2.CV_16SC2)
                self._maps[which] = maps

    def _pyramid(self, img: np.ndarray, which: str) -> np.ndarray:
        for _ in range(self.levels):
            img = cv2.pyrDown(img)
        m1, m2 = self._maps[which]
        return cv2.remap(img, m1, m2, interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)

    def rectify_left(self, left_raw: np.ndarray) -> np.ndarray:
        """The rectified left RGB image alone at the processing size, exactly as `rectify` returns it (for
        datasets of what the detector sees)."""
        if self.method == "full":
            return self.stereo_model.rectify(left_raw, "left", self.size)
        return self._pyramid(left_raw, "left")

    def rectify(self, left_raw: np.ndarray, right_raw: np.ndarray, full_left: bool = False,
                right_rgb: bool = False) -> RectifiedPair:
        """Rectified pair at the processing size (right as grey, which is all SGBM needs, unless `right_rgb`);
        `full_left` also returns the full-resolution rectified left image (for detectors that want it)."""
        sm = self.stereo_model
        expected = (sm.left.height, sm.left.width)
        for name, img in (("left", left_raw), ("right", right_raw)):
            if img.shape[:2] != expected:
                raise ValueError(f"{name} image: expected {expected[1]}x{expected[0]} (the calibration size), "
                                 f"got {img.shape[1]}x{img.shape[0]}")
        right_grey = right_raw if right_rgb or right_raw.ndim == 2 else cv2.cvtColor(right_raw, cv2.COLOR_RGB2GRAY)
        left_full = sm.rectify(left_raw, "left") if full_left else None
        if self.method == "full":
            if left_full is not None:
                left = cv2.resize(left_full, self.size, interpolation=cv2.INTER_AREA)
            else:
                left = sm.rectify(left_raw, "left", self.size)
            right = sm.rectify(right_grey, "right", self.size)
        else:
            left = self._pyramid(left_raw, "left")
            right = self._pyramid(right_grey, "right")
        return RectifiedPair(left, right, left_full)
