"""The `StereoMatcher` protocol and the disparity post-processing shared by all matchers."""
from __future__ import annotations

from typing import Protocol, runtime_checkable

import cv2
import numpy as np


@runtime_checkable
class StereoMatcher(Protocol):
    """Dense disparity of a rectified pair: `compute(left_rect, right_rect)` takes uint8 H x W x 3 RGB images
    and returns float32 H x W left-view disparity in pixels, 0 where there is none (d = u_left - u_right)."""

    def compute(self, left_rect: np.ndarray, right_rect: np.ndarray) -> np.ndarray:
        ...


def filter_speckles(disparity_px: np.ndarray, max_speckle_size_px: int, max_diff_px: float) -> np.ndarray:
    """Remove small disparity blobs as the paper's pipeline does (UPSTREAM §6.3):
    d <= 0 -> 0; round to int16 in 1/16 px; `cv2.filterSpeckles(newVal=0, maxSpeckleSize, maxDiff*16)`;
    back to float32 px. Connected regions (4-neighbours differing by <= max_diff_px) smaller than
    max_speckle_size_px pixels become 0. max_speckle_size_px = 0 disables the filter."""
    d = np.where(np.isfinite(disparity_px) & (disparity_px > 0), disparity_px, 0.0).astype(np.float32)
    if max_speckle_size_px <= 0:
        return d
    d16 = np.round(d * 16.0).clip(0, np.iinfo(np.int16).max).astype(np.int16)
    cv2.filterSpeckles(d16, 0, int(max_speckle_size_px), int(round(max_diff_px * 16.0)))
    return d16.astype(np.float32) / 16.0


def disparity_to_depth(disparity_px: np.ndarray, fx_px: float, baseline_m: float) -> np.ndarray:
    """Metric depth along the optical axis of the left rectified camera: Z = fx * B / d (m), NaN where d <= 0.
    fx_px is the rectified focal length at the disparity's resolution (horizontal), baseline_m from P."""
    d = np.asarray(disparity_px, dtype=np.float32)
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.float32(fx_px * baseline_m) / d
    z[~(d > 0)] = np.nan
    return z
