"""One 2D instance detection -> one 3D observation of a symptom instance (the instance layer's input,
pipeline/mapping/instances.py), placed at the depth of the mask's own surface.

Why not the mean of the mask's lifted points: at a mask's silhouette stereo bleeds onto whatever is behind
(background a decimetre or more farther) or in front (a twig), and a thin shoot's mask is mostly silhouette;
the points its rays pass through are not the symptom either. So, per detection, in the rectified processing
image (disparity d in px, focal length f in px, baseline B in m):

1. The mask is eroded by `erode_px` (kept as it is when fewer than `min_pixels` would remain), so silhouette
   pixels drop out.
2. Surface disparity: the mode of the remaining pixels' disparities. A window of half-width
   h = max(min_window_px, d^2 * surface_halfdepth_m / (f B)) (surface_halfdepth_m of depth expressed in
   disparity at that disparity: dd/dz = -d^2 / (f B)) slides over the sorted disparities; the window holding
   the most pixels wins (ties: the nearer surface, larger d). Pixels inside it are the inliers: background
   bleed and far outliers fall outside.
3. Position: z = f B / median(d_inliers), (u, v) = the inliers' median pixel, p_rect = z ((u - cx)/fx,
   (v - cy)/fy, 1), p_map = T_map_rect p_rect.
4. Uncertainty, in the rectified camera frame, then rotated to the map (S_map = R S_cam R^T):
       sigma_z  = z^2 / (f B) * sigma_disparity_px        (stereo depth from a disparity error)
       sigma_xy = z / f * sigma_pixel_px                  (where on the mask the centre is)
   each combined in quadrature with extent_sigma_m (the symptom's size: a fragment's centre is not the
   symptom's centre) : S_cam = diag(sigma_xy^2 + e^2, sigma_xy^2 + e^2, sigma_z^2 + e^2).
A detection with fewer than `min_pixels` measured pixels gives no observation (no depth to place it at).

5. Ambiguous depth: when fewer than `ambiguous_measured_fraction` of the mask's own pixels (before the fill
   below) have a disparity, the depth found is mostly not the mask's own: a thin far shoot's few measured
   pixels carry a nearer twig's disparity (the matcher's foreground fattening), a symptom nearer than the
   matcher's disparity range has none and the fill finds the background. On the tuning trees' labelled
   detections (oracle trees 0-11, network 700-711, SIMULATED) such observations were 7 of the oracle's 10 and
   84 of the network's 90 detections placed more than 0.15 m from their symptom, against 3 of 71 and 11 of
   229 placed within 0.10 m. The observation then keeps its direction but not its depth: the covariance is
   long along the line of sight r = p_rect / |p_rect|,
       S_cam = (sigma_xy^2 + e^2) (I - r r^T) + ambiguous_sigma_m^2 r r^T,
   so the instance layer (pipeline/mapping/instances.py: long axes) joins it to the instance its line of
   sight passes through, takes the position from the other sightings, and does not report an instance only
   such sightings support until another direction places it.

Thin masks (a crook's hook seen at 0.6 m or more is 2-4 px wide): the matcher leaves most of their pixels
unmeasured (a block wider than the shoot) or measures only a few bled ones, so step 1 is preceded by a fill:
while fewer than max(min_pixels, min_measured_fraction * mask pixels) of the mask's pixels are measured, the
mask is dilated by one pixel (3 x 3), at most `fill_px` times. The matcher's foreground fattening gives the
pixels just around a thin shoot the shoot's own disparity, so the window of step 2 still finds its surface;
the fill only ever adds pixels next to the mask.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from pipeline.mapping.instances import Observation
from pipeline.perception.detection import Detection, integer_box


@dataclass
class ObservationOptions:
    """Options of the placement (TOML sub-table [perception.observation]); module docstring for each.
    calibrate_scores: give each observation the evidence P(real) of the detector's stored score calibration
    (pipeline/perception/score_calibration.py; Perception looks it up), when there is one."""

    erode_px: int = 1
    min_pixels: int = 3
    surface_halfdepth_m: float = 0.025
    min_window_px: float = 0.75
    sigma_disparity_px: float = 0.5
    sigma_pixel_px: float = 3.0
    extent_sigma_m: float = 0.015
    fill_px: int = 3
    min_measured_fraction: float = 0.25
    calibrate_scores: bool = True
    ambiguous_measured_fraction: float = 0.3
    ambiguous_sigma_m: float = 0.5

    def __post_init__(self) -> None:
        if self.erode_px < 0 or self.min_pixels < 1:
            raise ValueError(f"erode_px >= 0 and min_pixels >= 1, got {self.erode_px}, {self.min_pixels}")
        if not isinstance(self.fill_px, int) or self.fill_px < 0:
            raise ValueError(f"fill_px: must be an integer >= 0, got {self.fill_px!r}")
        for name in ("min_measured_fraction", "ambiguous_measured_fraction"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name}: must be in [0, 1], got {getattr(self, name)!r}")
        for name in ("surface_halfdepth_m", "min_window_px", "sigma_disparity_px", "sigma_pixel_px",
                     "extent_sigma_m", "ambiguous_sigma_m"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: must be > 0, got {getattr(self, name)!r}")


def surface_disparity(d: np.ndarray, fB: float, options: ObservationOptions) -> tuple[float, np.ndarray]:
    """(median inlier disparity, inlier mask) of disparities d (px, all > 0): step 2 of the module docstring."""
    order = np.argsort(d, kind="stable")
    ds = d[order]
    h = np.maximum(options.min_window_px, ds * ds * options.surface_halfdepth_m / fB)
    lo = np.searchsorted(ds, ds - h, side="left")
    hi = np.searchsorted(ds, ds + h, side="right")
    count = hi - lo
    best = int(np.flatnonzero(count == count.max())[-1])   # the last = the largest disparity: the nearer one
    inl_sorted = np.zeros(len(ds), dtype=bool)
    inl_sorted[lo[best]:hi[best]] = True
    inliers = np.zeros(len(d), dtype=bool)
    inliers[order] = inl_sorted
    return float(np.median(d[inliers])), inliers


def fill_thin_mask(mask: np.ndarray, valid: np.ndarray, options: ObservationOptions) -> np.ndarray:
    """The mask dilated (3 x 3, inside its box) until at least max(min_pixels, min_measured_fraction * its
    pixels) of it are measured (`valid`), at most fill_px times (module docstring: thin masks)."""
    need = max(options.min_pixels, options.min_measured_fraction * np.count_nonzero(mask))
    if options.fill_px == 0 or not mask.any() or np.count_nonzero(mask & valid) >= need:
        return mask
    grown = mask.astype(np.uint8)
    kernel = np.ones((3, 3), np.uint8)
    for _ in range(options.fill_px):
        grown = cv2.dilate(grown, kernel, borderType=cv2.BORDER_CONSTANT, borderValue=0)
        if np.count_nonzero(grown.astype(bool) & valid) >= need:
            break
    return grown.astype(bool)


def place_detection(det: Detection, disparity_px: np.ndarray, intrinsics, baseline_m: float,
                    T_map_rect: np.ndarray, options: ObservationOptions | None = None,
                    calibration: Callable[[int, float], float] | None = None) -> Observation | None:
    """The 3D observation of one detection (module docstring), or None when its mask has too few measured
    pixels. disparity_px: the processing image's disparity (px, NaN or <= 0 = none); intrinsics: fx, fy, cx,
    cy of that image; T_map_rect: 4x4 rectified left camera -> map; calibration(class_id, score) -> P(real),
    the observation's evidence (None: uncalibrated)."""
    h, w = disparity_px.shape
    x1, y1, x2, y2 = integer_box(np.asarray(det.box_xyxy, dtype=np.float64), w, h)
    if x2 <= x1 or y2 <= y1:
        return None
    return place_box(int(det.class_id), float(det.score), (x1, y1, x2, y2), det.mask, disparity_px[y1:y2, x1:x2],
                     intrinsics, baseline_m, T_map_rect, options, calibration)


def place_box(class_id: int, score: float, box: tuple[int, int, int, int], mask: np.ndarray | None,
              disp: np.ndarray, intrinsics, baseline_m: float, T_map_rect: np.ndarray,
              options: ObservationOptions | None = None,
              calibration: Callable[[int, float], float] | None = None) -> Observation | None:
    """`place_detection` on one detection's integer box [x1, x2) x [y1, y2) of the processing image, its mask
    (box-sized, or None = the whole box) and the disparity inside the box (what a recorded view keeps, so the
    placement can be replayed offline: benchmarks/instances_replay.py)."""
    opt = options or ObservationOptions()
    x1, y1, x2, y2 = box
    if mask is not None and mask.shape == (y2 - y1, x2 - x1):
        mask = mask.astype(bool)
    else:
        mask = np.ones((y2 - y1, x2 - x1), dtype=bool)
    valid = np.isfinite(disp) & (disp > 0)
    filled = fill_thin_mask(mask, valid, opt)
    use = filled & valid
    if opt.erode_px > 0 and filled is mask:        # a filled (thin) mask has no interior to erode to
        er = cv2.erode(mask.astype(np.uint8), np.ones((3, 3), np.uint8), iterations=opt.erode_px,
                       borderType=cv2.BORDER_CONSTANT, borderValue=0).astype(bool)
        if np.count_nonzero(er & valid) >= opt.min_pixels:
            use = er & valid
    vv, uu = np.nonzero(use)
    if len(uu) < opt.min_pixels:
        return None
    d = disp[vv, uu].astype(np.float64)
    fx, fy, cx, cy = float(intrinsics.fx), float(intrinsics.fy), float(intrinsics.cx), float(intrinsics.cy)
    fB = fx * float(baseline_m)
    d_med, inl = surface_disparity(d, fB, opt)
    z = fB / d_med
    u = float(np.median(uu[inl])) + x1
    v = float(np.median(vv[inl])) + y1
    p_rect = np.array([(u - cx) * z / fx, (v - cy) * z / fy, z])
    T = np.asarray(T_map_rect, dtype=np.float64)
    R = T[:3, :3]
    e2 = opt.extent_sigma_m ** 2
    s_xy = z / fx * opt.sigma_pixel_px
    s_z = z * z / fB * opt.sigma_disparity_px
    if np.count_nonzero(mask & valid) < opt.ambiguous_measured_fraction * np.count_nonzero(mask):
        r = p_rect / np.linalg.norm(p_rect)        # step 5: ambiguous depth, long along the line of sight
        S_cam = (s_xy ** 2 + e2) * (np.eye(3) - np.outer(r, r)) + opt.ambiguous_sigma_m ** 2 * np.outer(r, r)
    else:
        S_cam = np.diag([s_xy ** 2 + e2, s_xy ** 2 + e2, s_z ** 2 + e2])
    return Observation(int(class_id), float(score), R @ p_rect + T[:3, 3], R @ S_cam @ R.T,
                       (float(x1), float(y1), float(x2), float(y2)), int(np.count_nonzero(inl)),
                       None if calibration is None else float(calibration(int(class_id), float(score))))


def place_detections(detections: list[Detection], disparity_px: np.ndarray, intrinsics, baseline_m: float,
                     T_map_rect: np.ndarray, options: ObservationOptions | None = None,
                     calibration: Callable[[int, float], float] | None = None) -> list[Observation]:
    """`place_detection` for each detection, in their order; those without depth are left out."""
    out = []
    for det in detections:
        o = place_detection(det, disparity_px, intrinsics, baseline_m, T_map_rect, options, calibration)
        if o is not None:
            out.append(o)
    return out


__all__ = ["ObservationOptions", "fill_thin_mask", "place_box", "place_detection", "place_detections", "surface_disparity"]
