"""OpenCV semi-global block matching tuned for thin apple branches at 0.3-0.9 m."""
from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from pipeline.perception.stereo import filter_speckles

_MODES = {"sgbm": cv2.STEREO_SGBM_MODE_SGBM, "3way": cv2.STEREO_SGBM_MODE_SGBM_3WAY,
          "hh": cv2.STEREO_SGBM_MODE_HH, "hh4": cv2.STEREO_SGBM_MODE_HH4}


@dataclass
class SgbmOptions:
    """Options of `SgbmMatcher` (TOML section [perception.sgbm]).

    The disparity search range is derived from the working depth range and the rectified geometry:
    d = fx*B/Z, so min_disparity = floor(fx*B/max_depth_m) and the range up to ceil(fx*B/min_depth_m),
    rounded up to a multiple of 16 (OpenCV's requirement). Pixels whose true depth lies outside
    [min_depth_m, max_depth_m] get no (or a wrong, then filtered) disparity.

    block_size_px: matching window (odd, 1-11). Small windows keep 1 cm branches (6-18 px wide at 0.3-0.9 m
        at 448 x 336) intact; larger ones fatten thin structures against the background.
    p1_per_pixel, p2_per_pixel: smoothness penalties per window pixel: P1 = p1*block^2, P2 = p2*block^2
        (OpenCV suggests 8 and 32). Defaults 3 px with 4/16 were chosen on simulated captures of sim tree 1
        at 448 x 336: wrong depths (> 2 % off) 4.9 % of the in-range pixels vs 7.0 % for 5 px with 8/32,
        valid-and-right 69.5 % vs 68.7 %; 7 px was worse on both.
    uniqueness_ratio_pct: the best cost must beat the second best by this margin (%).
    disp12_max_diff_px: left-right consistency check tolerance (px); < 0 disables it.
    pre_filter_cap: clip of the x-derivative prefilter.
    mode: "3way" (fastest, 3 directions: PERCEPTION.md §3.1), "sgbm" (5 directions), "hh", "hh4".
    speckle_max_size_px, speckle_max_diff_px: post-filter as the paper's code (blobs smaller than this many
        pixels whose disparity differs by <= diff px from their neighbours are removed); 0 size disables.
    texture_threshold_dn, texture_window_px: pixels whose grey-level standard deviation over a
        window x window neighbourhood of the left image is below this many digital numbers get no disparity.
        SGBM's smoothness term otherwise spreads branch disparities over the dark, textureless background the
        flash leaves behind the tree: on simulated captures of sim tree 1 at 448 x 336, 36 % of background
        pixels got a (phantom) depth < 1.2 m without this filter and 6 % with 2 DN, at the cost of 2 % of
        the valid tree pixels (benchmarks/perception.py). 0 disables.
    """

    min_depth_m: float = 0.25
    max_depth_m: float = 1.2
    block_size_px: int = 3
    p1_per_pixel: int = 4
    p2_per_pixel: int = 16
    uniqueness_ratio_pct: int = 10
    disp12_max_diff_px: int = 1
    pre_filter_cap: int = 31
    mode: str = "3way"
    speckle_max_size_px: int = 120
    speckle_max_diff_px: float = 1.0
    texture_threshold_dn: float = 2.0
    texture_window_px: int = 5

    def __post_init__(self) -> None:
        if not 0.0 < self.min_depth_m < self.max_depth_m:
            raise ValueError(f"min_depth_m, max_depth_m: must satisfy 0 < min < max, got {self.min_depth_m}, "
                             f"{self.max_depth_m}")
        if self.block_size_px % 2 != 1 or not 1 <= self.block_size_px <= 11:
            raise ValueError(f"block_size_px: must be odd in [1, 11], got {self.block_size_px}")
        if not 0 <= self.p1_per_pixel < self.p2_per_pixel:
            raise ValueError(f"p1_per_pixel, p2_per_pixel: must satisfy 0 <= p1 < p2, got {self.p1_per_pixel}, "
                             f"{self.p2_per_pixel}")
        if not 0 <= self.uniqueness_ratio_pct <= 100:
            raise ValueError(f"uniqueness_ratio_pct: must be in [0, 100], got {self.uniqueness_ratio_pct}")
        if not 1 <= self.pre_filter_cap <= 63:
            raise ValueError(f"pre_filter_cap: must be in [1, 63], got {self.pre_filter_cap}")
        if self.mode not in _MODES:
            raise ValueError(f"mode: must be one of {sorted(_MODES)}, got {self.mode!r}")
        if self.speckle_max_size_px < 0:
            raise ValueError(f"speckle_max_size_px: must be >= 0, got {self.speckle_max_size_px}")
        if self.speckle_max_diff_px < 0:
            raise ValueError(f"speckle_max_diff_px: must be >= 0, got {self.speckle_max_diff_px}")
        if self.texture_threshold_dn < 0:
            raise ValueError(f"texture_threshold_dn: must be >= 0, got {self.texture_threshold_dn}")
        if self.texture_window_px < 3 or self.texture_window_px % 2 != 1:
            raise ValueError(f"texture_window_px: must be odd and >= 3, got {self.texture_window_px}")


def disparity_range(fx_px: float, baseline_m: float, min_depth_m: float, max_depth_m: float) -> tuple[int, int]:
    """(min_disparity, num_disparities) covering depths [min_depth_m, max_depth_m]: d = fx*B/Z px,
    num_disparities a multiple of 16."""
    fb = fx_px * baseline_m
    d_min = max(int(math.floor(fb / max_depth_m)), 0)
    d_max = int(math.ceil(fb / min_depth_m))
    num = max(16, int(math.ceil((d_max - d_min + 1) / 16.0)) * 16)
    return d_min, num


def low_texture(grey: np.ndarray, window_px: int, threshold_dn: float) -> np.ndarray:
    """Pixels whose grey-level standard deviation over a window_px x window_px box is below threshold_dn:
    sqrt(E[g^2] - E[g]^2) < t."""
    g = grey.astype(np.float32)
    k = (window_px, window_px)
    mean = cv2.boxFilter(g, -1, k, borderType=cv2.BORDER_REFLECT)
    mean_sq = cv2.boxFilter(g * g, -1, k, borderType=cv2.BORDER_REFLECT)
    return (mean_sq - mean * mean) < np.float32(threshold_dn * threshold_dn)


class SgbmMatcher:
    """`StereoMatcher` using `cv2.StereoSGBM` on grey rectified images (left view disparity, px)."""

    needs_color = False  # RGB or grey inputs; matched as grey

    def __init__(self, options: SgbmOptions, fx_px: float, baseline_m: float):
        if not (fx_px > 0 and baseline_m > 0):
            raise ValueError(f"SgbmMatcher: fx_px and baseline_m must be > 0, got {fx_px}, {baseline_m}")
        self.options = options
        self.min_disparity, self.num_disparities = disparity_range(
            fx_px, baseline_m, options.min_depth_m, options.max_depth_m)
        b = options.block_size_px
        self._sgbm = cv2.StereoSGBM.create(
            minDisparity=self.min_disparity, numDisparities=self.num_disparities, blockSize=b,
            P1=options.p1_per_pixel * b * b, P2=options.p2_per_pixel * b * b,
            disp12MaxDiff=options.disp12_max_diff_px, preFilterCap=options.pre_filter_cap,
            uniquenessRatio=options.uniqueness_ratio_pct,
            speckleWindowSize=0, speckleRange=0,  # speckles are filtered afterwards, as the paper's code
            mode=_MODES[options.mode])

    def compute(self, left_rect: np.ndarray, right_rect: np.ndarray) -> np.ndarray:
        """Disparity (float32 px, 0 = none) of a rectified RGB (or grey) pair, speckle-filtered.

        OpenCV leaves the leftmost min_disparity + num_disparities columns invalid; both images are padded on
        the left by that many replicated columns so those columns are matched too, and any disparity d > u
        (its match would lie left of the right image, i.e. on the padding) is discarded."""
        gl = cv2.cvtColor(left_rect, cv2.COLOR_RGB2GRAY) if left_rect.ndim == 3 else left_rect
        gr = cv2.cvtColor(right_rect, cv2.COLOR_RGB2GRAY) if right_rect.ndim == 3 else right_rect
        pad = self.min_disparity + self.num_disparities
        gl = cv2.copyMakeBorder(gl, 0, 0, pad, 0, cv2.BORDER_REPLICATE)
        gr = cv2.copyMakeBorder(gr, 0, 0, pad, 0, cv2.BORDER_REPLICATE)
        d16 = self._sgbm.compute(gl, gr)[:, pad:]
        d = d16.astype(np.float32) / 16.0
        d[d16 < self.min_disparity * 16] = 0.0  # invalid = (minDisparity - 1) * 16
        d[d > np.arange(d.shape[1], dtype=np.float32)[None, :]] = 0.0
        if self.options.texture_threshold_dn > 0:
            d[low_texture(gl[:, pad:], self.options.texture_window_px, self.options.texture_threshold_dn)] = 0.0
        return filter_speckles(d, self.options.speckle_max_size_px, self.options.speckle_max_diff_px)
