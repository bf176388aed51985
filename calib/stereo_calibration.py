"""Stereo calibration from ChArUco views: per-camera intrinsics, extrinsics, rectification, and a report.

Steps (OpenCV, plumb-bob model):

1. detect the board in every left and right image (:class:`calib.charuco.CharucoBoardDetector`); a view
   with fewer than ``min_corners`` corners is rejected with the reason;
2. ``cv2.calibrateCameraExtended`` per camera; the worst view is rejected and the camera re-calibrated
   while it is an outlier of the set's own spread -- above median + ``outlier_sigmas`` x the robust sigma
   (1.4826 x the median absolute deviation) of the per-view errors -- or above ``max_view_error_px``; a
   view under ``min_reject_error_px`` is never rejected (corner detection noise alone gives that much);
3. ``cv2.stereoCalibrateExtended`` on the corners seen by both cameras (intrinsics fixed at step 2's,
   ``CALIB_FIX_INTRINSIC``) gives ``x_right = R x_left + T``;
4. ``cv2.stereoRectify`` (``CALIB_ZERO_DISPARITY``, ``alpha``) gives R1, R2, P1, P2 -> the two camera_info;
5. checks: the epipolar error (|v_left - v_right| of the same corner after rectification, px), image
   coverage by corners (fraction of ``coverage_grid`` cells hit), and advice on what to capture next.
"""
from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np

from calib.board import BoardSpec
from calib.camera_info import CameraInfo, save_camera_info
from calib.charuco import CharucoBoardDetector, CharucoView
from calib.errors import CalibrationFailed


@dataclass
class StereoCalibrationOptions:
    """Options of ``calib stereo`` (TOML section ``[calib.stereo]``)."""

    #: A view needs at least this many board corners (per camera) to be used.
    min_corners: int = 12
    #: Fewer accepted views than this is an error (intrinsics + distortion need varied views).
    min_views: int = 6
    #: Views whose RMS reprojection error is above this are rejected whatever the set (px).
    max_view_error_px: float = 1.0
    #: ... as are views whose error is above median + this many robust sigmas (1.4826 x MAD) of the set's
    #: per-view errors: a limit relative to the set's own spread (a fixed multiple of the median rejected
    #: good 0.10-0.17 px views of a set whose median was 0.03 px).
    outlier_sigmas: float = 4.0
    #: Views below this RMS error are never rejected (px): sub-pixel corner noise alone reaches 0.1-0.3 px
    #: on real images, so rejecting them only removes constraints.
    min_reject_error_px: float = 0.3
    #: Fix the radial k3 term at 0 (plumb_bob with 5 coefficients, as the rig's files); free k3 overfits
    #: with few views.
    fix_k3: bool = True
    #: cv2.stereoRectify alpha: 0 = only valid pixels in the rectified image, 1 = all source pixels,
    #: -1 = OpenCV's default.
    rectify_alpha: float = 0.0
    #: Coverage grid (columns, rows) over the image for the coverage measure.
    coverage_grid: tuple[int, int] = (8, 6)
    #: Coverage below this fraction of cells triggers capture advice.
    min_coverage: float = 0.7
    #: The epipolar check fails (error) above this RMS |v_left - v_right| (px).
    max_epipolar_rms_px: float = 1.0

    def __post_init__(self) -> None:
        if self.min_corners < 6:
            raise ValueError(f"min_corners: must be >= 6 (calibrateCamera needs them), got {self.min_corners}")
        if self.min_views < 3:
            raise ValueError(f"min_views: must be >= 3, got {self.min_views}")
        if not self.max_view_error_px > 0:
            raise ValueError(f"max_view_error_px: must be > 0, got {self.max_view_error_px}")
        if not self.outlier_sigmas > 0:
            raise ValueError(f"outlier_sigmas: must be > 0, got {self.outlier_sigmas}")
        if not 0 <= self.min_reject_error_px <= self.max_view_error_px:
            raise ValueError(f"min_reject_error_px: must be in [0, max_view_error_px], got {self.min_reject_error_px}")
        if not (self.rectify_alpha == -1 or 0 <= self.rectify_alpha <= 1):
            raise ValueError(f"rectify_alpha: must be -1 or in [0, 1], got {self.rectify_alpha}")
        self.coverage_grid = tuple(int(v) for v in self.coverage_grid)  # type: ignore[assignment]
        if len(self.coverage_grid) != 2 or min(self.coverage_grid) < 1:
            raise ValueError(f"coverage_grid: must be two positive integers, got {self.coverage_grid}")
        if not 0 <= self.min_coverage <= 1:
            raise ValueError(f"min_coverage: must be in [0, 1], got {self.min_coverage}")
        if not self.max_epipolar_rms_px > 0:
            raise ValueError(f"max_epipolar_rms_px: must be > 0, got {self.max_epipolar_rms_px}")


@dataclass
class ViewReport:
    """One stereo view: its name, corners per camera, RMS errors (px) and whether/why it was rejected."""

    name: str
    corners_left: int = 0
    corners_right: int = 0
    error_left_px: float | None = None
    error_right_px: float | None = None
    error_stereo_px: float | None = None
    rejected: str | None = None


@dataclass
class MonoCalibration:
    """One camera's calibration: K (3,3), D (5,), RMS reprojection error (px) over the used views."""

    K: np.ndarray
    D: np.ndarray
    rms_px: float
    per_view_px: dict[str, float]
    rvecs: list[np.ndarray]
    tvecs: list[np.ndarray]


@dataclass
class StereoCalibrationResult:
    """The calibrated pair: camera_info of both cameras, x_right = R x_left + T (m), and the report."""

    left: CameraInfo
    right: CameraInfo
    R: np.ndarray
    T: np.ndarray
    rms_left_px: float
    rms_right_px: float
    rms_stereo_px: float
    baseline_m: float
    epipolar_rms_px: float
    epipolar_max_px: float
    coverage_left: float
    coverage_right: float
    views: list[ViewReport] = field(default_factory=list)
    advice: list[str] = field(default_factory=list)

    def report_dict(self) -> dict:
        f = lambda v: None if v is None else round(float(v), 4)  # noqa: E731
        return {
            "left": {"fx": f(self.left.K[0, 0]), "fy": f(self.left.K[1, 1]), "cx": f(self.left.K[0, 2]),
                     "cy": f(self.left.K[1, 2]), "D": [f(v) for v in self.left.D], "rms_px": f(self.rms_left_px),
                     "coverage": f(self.coverage_left)},
            "right": {"fx": f(self.right.K[0, 0]), "fy": f(self.right.K[1, 1]), "cx": f(self.right.K[0, 2]),
                      "cy": f(self.right.K[1, 2]), "D": [f(v) for v in self.right.D], "rms_px": f(self.rms_right_px),
                      "coverage": f(self.coverage_right)},
            "stereo": {"R_right_left": np.round(self.R, 8).tolist(), "T_right_left_m": np.round(self.T, 6).tolist(),
                       "baseline_m": f(self.baseline_m), "rms_px": f(self.rms_stereo_px),
                       "rectified_f_px": f(self.left.P[0, 0])},
            "epipolar_check": {"rms_px": f(self.epipolar_rms_px), "max_px": f(self.epipolar_max_px)},
            "views": [{k: (f(v) if isinstance(v, float) else v) for k, v in asdict(r).items()} for r in self.views],
            "advice": self.advice,
        }


def _region_name(cx: float, cy: float) -> str:
    col = "left" if cx < 1 / 3 else "right" if cx > 2 / 3 else "centre"
    row = "top" if cy < 1 / 3 else "bottom" if cy > 2 / 3 else "middle"
    return "centre" if (col, row) == ("centre", "middle") else f"{row}-{col}"


def corner_coverage(points: list[np.ndarray], size: tuple[int, int], grid: tuple[int, int]) -> tuple[float, list[str]]:
    """Fraction of the ``grid`` (cols, rows) cells of an image of ``size`` hit by at least one corner, and the
    names of image regions (3x3: top-left ... bottom-right) holding empty cells."""
    w, h = size
    gc, gr = grid
    hit = np.zeros((gr, gc), bool)
    for p in points:
        if len(p) == 0:
            continue
        c = np.clip((p[:, 0] / w * gc).astype(int), 0, gc - 1)
        r = np.clip((p[:, 1] / h * gr).astype(int), 0, gr - 1)
        hit[r, c] = True
    empty = sorted({_region_name((c + 0.5) / gc, (r + 0.5) / gr) for r, c in zip(*np.nonzero(~hit))})
    return float(hit.mean()), empty


def view_error_limit(per_view_px: np.ndarray, opts: StereoCalibrationOptions) -> tuple[float, str]:
    """The rejection limit (px) for per-view RMS errors and how it was set: median + ``outlier_sigmas`` x
    1.4826 x MAD of the set, at least ``min_reject_error_px``, at most ``max_view_error_px``."""
    e = np.asarray(per_view_px, np.float64)
    med = float(np.median(e))
    sigma = 1.4826 * float(np.median(np.abs(e - med)))
    rel = med + opts.outlier_sigmas * sigma
    if rel >= opts.max_view_error_px:
        return opts.max_view_error_px, f"max_view_error_px; the set's median {med:.3f} px, robust sigma {sigma:.3f} px"
    if rel <= opts.min_reject_error_px:
        return opts.min_reject_error_px, (f"min_reject_error_px floor; the set's median {med:.3f} px + "
                                          f"{opts.outlier_sigmas:g} x robust sigma {sigma:.3f} px is below it")
    return rel, f"the set's median {med:.3f} px + {opts.outlier_sigmas:g} x robust sigma {sigma:.3f} px"


def _calibrate_mono(names: list[str], views: list[CharucoView], size: tuple[int, int],
                    opts: StereoCalibrationOptions, which: str) -> tuple[MonoCalibration, dict[str, str]]:
    """calibrateCamera with outlier-view rejection; returns the calibration and {name: rejection reason}."""
    rejected: dict[str, str] = {}
    use = list(range(len(views)))
    flags = cv2.CALIB_FIX_K3 if opts.fix_k3 else 0
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    # Reject the worst view above the limit, re-fit, repeat: one bad view inflates the errors of good views
    # (notably those of similar pose) in the fit that contains it, so rejecting all at once overshoots.
    while True:
        if len(use) < opts.min_views:
            raise CalibrationFailed(which, "calibrateCamera",
                                    f"too few usable views: {len(use)} (need {opts.min_views}); rejected: "
                                    + ("; ".join(f"{k}: {v}" for k, v in rejected.items()) or "none"))
        obj = [views[i].object_points.astype(np.float32) for i in use]
        img = [views[i].image_points.astype(np.float32).reshape(-1, 1, 2) for i in use]
        rms, K, D, rvecs, tvecs, _si, _se, per_view = cv2.calibrateCameraExtended(
            obj, img, size, None, None, flags=flags, criteria=crit)
        per_view = np.asarray(per_view).reshape(-1)
        limit, why = view_error_limit(per_view, opts)
        worst = int(np.argmax(per_view))
        if per_view[worst] <= limit:
            break
        rejected[names[use[worst]]] = f"{which} reprojection error {per_view[worst]:.3f} px > {limit:.3f} px ({why})"
        use.pop(worst)
    mono = MonoCalibration(K, np.asarray(D, np.float64).reshape(-1)[:5], float(rms),
                           {names[i]: float(e) for i, e in zip(use, per_view)}, list(rvecs), list(tvecs))
    return mono, rejected


def _common(a: CharucoView, b: CharucoView) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    ids, ia, ib = np.intersect1d(a.ids, b.ids, return_indices=True)
    return a.object_points[ia], a.image_points[ia], b.image_points[ib]


def calibrate_stereo(pairs: list[tuple[str, np.ndarray, np.ndarray]], spec: BoardSpec,
                     opts: StereoCalibrationOptions | None = None, camera_names: tuple[str, str] = ("left", "right"),
                     source: str = "<pairs>") -> StereoCalibrationResult:
    """Calibrate a horizontal stereo pair from ``pairs`` of (name, left raw image, right raw image) showing
    the ChArUco board ``spec``. Raises CalibrationFailed for inconsistent image sizes, no board in any
    view, too few usable views, a failed epipolar check, or a right camera not to the right of the left."""
    opts = opts or StereoCalibrationOptions()
    if not pairs:
        raise CalibrationFailed(source, "input", "no image pairs")
    size = None
    for name, left_img, right_img in pairs:
        for which, img in (("left", left_img), ("right", right_img)):
            s = (img.shape[1], img.shape[0])
            if size is None:
                size = s
            elif s != size:
                raise CalibrationFailed(f"{source}/{name}", "image size",
                                        f"{which} image is {s[0]}x{s[1]}, the first image is {size[0]}x{size[1]}: "
                                        f"all images must come from the same cameras at the same resolution")
    assert size is not None
    det = CharucoBoardDetector(spec)
    reports: dict[str, ViewReport] = {}
    det_l: dict[str, CharucoView] = {}
    det_r: dict[str, CharucoView] = {}
    for name, left_img, right_img in pairs:
        rep = ViewReport(name)
        reports[name] = rep
        reasons = []
        for which, img, store in (("left", left_img, det_l), ("right", right_img, det_r)):
            v, why = det.try_detect(img, f"{source}/{name}:{which}", opts.min_corners)
            if v is not None:
                store[name] = v
                setattr(rep, f"corners_{which}", len(v))
            else:
                reasons.append(f"{which}: {why}")
        if reasons:
            rep.rejected = "; ".join(reasons)
    if not det_l and not det_r:
        first = next(iter(reports.values())).rejected
        raise CalibrationFailed(source, "board detection",
                                f"the board ({spec.describe()}) was found in none of {len(pairs)} pairs; "
                                f"first pair: {first}")
    names = [n for n, _, _ in pairs if n in det_l and n in det_r]
    if len(names) < opts.min_views:
        raise CalibrationFailed(source, "views", f"too few views with the board in both cameras: {len(names)} "
                                f"(need {opts.min_views}); rejected: "
                                + "; ".join(f"{r.name}: {r.rejected}" for r in reports.values() if r.rejected))
    mono_l, rej_l = _calibrate_mono(names, [det_l[n] for n in names], size, opts, camera_names[0])
    mono_r, rej_r = _calibrate_mono(names, [det_r[n] for n in names], size, opts, camera_names[1])
    for n, why in {**rej_l, **rej_r}.items():
        reports[n].rejected = "; ".join(x for x in (reports[n].rejected, why) if x)
    for n, e in mono_l.per_view_px.items():
        reports[n].error_left_px = e
    for n, e in mono_r.per_view_px.items():
        reports[n].error_right_px = e
    used = [n for n in names if n not in rej_l and n not in rej_r]
    obj, il, ir = [], [], []
    used_stereo = []
    for n in used:
        o, a, b = _common(det_l[n], det_r[n])
        if len(o) >= opts.min_corners:
            obj.append(o.astype(np.float32))
            il.append(a.astype(np.float32).reshape(-1, 1, 2))
            ir.append(b.astype(np.float32).reshape(-1, 1, 2))
            used_stereo.append(n)
        else:
            reports[n].rejected = f"only {len(o)} corners seen by both cameras (need {opts.min_corners})"
    if len(used_stereo) < opts.min_views:
        raise CalibrationFailed(source, "stereoCalibrate", f"too few views with {opts.min_corners}+ corners "
                                f"common to both cameras: {len(used_stereo)} (need {opts.min_views})")
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    out = cv2.stereoCalibrateExtended(obj, il, ir, mono_l.K, mono_l.D, mono_r.K, mono_r.D, size,
                                      np.eye(3), np.zeros((3, 1)), flags=cv2.CALIB_FIX_INTRINSIC, criteria=crit)
    rms_st, K1, D1, K2, D2, R, T = out[:7]
    per_view_st = np.asarray(out[-1]).reshape(len(used_stereo), -1)
    for n, e in zip(used_stereo, per_view_st):
        reports[n].error_stereo_px = float(np.sqrt(np.mean(np.square(e))))
    T = np.asarray(T, np.float64).reshape(3, 1)
    if T[0, 0] >= 0:
        raise CalibrationFailed(source, "stereoCalibrate",
                                f"the right camera is not to the right of the left (T = {T.ravel().round(4)} m): "
                                f"left and right images swapped?")
    R1, R2, P1, P2, _Q, _roi1, _roi2 = cv2.stereoRectify(K1, D1, K2, D2, size, R, T, flags=cv2.CALIB_ZERO_DISPARITY,
                                                         alpha=opts.rectify_alpha)
    w, h = size
    left = CameraInfo(camera_names[0], w, h, K1, np.asarray(D1).reshape(-1)[:5], R1, P1)
    right = CameraInfo(camera_names[1], w, h, K2, np.asarray(D2).reshape(-1)[:5], R2, P2)
    # epipolar check on the corners: after rectification the same corner must lie on the same row
    dv = []
    for n in used_stereo:
        _o, a, b = _common(det_l[n], det_r[n])
        ra = cv2.undistortPoints(a.reshape(-1, 1, 2), K1, D1, R=R1, P=P1).reshape(-1, 2)
        rb = cv2.undistortPoints(b.reshape(-1, 1, 2), K2, D2, R=R2, P=P2).reshape(-1, 2)
        dv.append(ra[:, 1] - rb[:, 1])
    dv = np.concatenate(dv)
    epi_rms, epi_max = float(np.sqrt(np.mean(dv ** 2))), float(np.abs(dv).max())
    if epi_rms > opts.max_epipolar_rms_px:
        raise CalibrationFailed(source, "rectification check",
                                f"epipolar error RMS {epi_rms:.2f} px (max {epi_max:.2f}) > "
                                f"{opts.max_epipolar_rms_px} px: "
                                f"images of a pair not simultaneous, or the cameras moved between captures")
    cov_l, empty_l = corner_coverage([det_l[n].image_points for n in used_stereo], size, opts.coverage_grid)
    cov_r, empty_r = corner_coverage([det_r[n].image_points for n in used_stereo], size, opts.coverage_grid)
    advice = capture_advice(cov_l, empty_l, cov_r, empty_r, [det_l[n] for n in used_stereo], mono_l, opts,
                            len(used_stereo))
    return StereoCalibrationResult(
        left=left, right=right, R=np.asarray(R, np.float64), T=T.ravel(), rms_left_px=mono_l.rms_px,
        rms_right_px=mono_r.rms_px, rms_stereo_px=float(rms_st), baseline_m=float(np.linalg.norm(T)),
        epipolar_rms_px=epi_rms, epipolar_max_px=epi_max, coverage_left=cov_l, coverage_right=cov_r,
        views=[reports[n] for n, _, _ in pairs], advice=advice)


def capture_advice(cov_l: float, empty_l: list[str], cov_r: float, empty_r: list[str], views_l: list[CharucoView],
                   mono_l: MonoCalibration, opts: StereoCalibrationOptions, n_views: int) -> list[str]:
    """What to capture next: uncovered image regions, missing tilt variety, too few views."""
    advice = []
    if cov_l < opts.min_coverage:
        advice.append(f"left image coverage {cov_l:.0%} < {opts.min_coverage:.0%}: capture views with the board "
                      f"in the {', '.join(empty_l)} of the image")
    if cov_r < opts.min_coverage:
        advice.append(f"right image coverage {cov_r:.0%} < {opts.min_coverage:.0%}: capture views with the board "
                      f"in the {', '.join(empty_r)} of the image")
    tilts = []
    for rv in mono_l.rvecs:
        Rm = cv2.Rodrigues(np.asarray(rv, np.float64))[0]
        tilts.append(math.degrees(math.acos(min(1.0, abs(float(Rm[2, 2]))))))
    if tilts and max(tilts) < 20.0:
        advice.append(f"all views are within {max(tilts):.0f} deg of fronto-parallel: add views with the board "
                      f"tilted 20-45 deg (left/right and up/down) to pin down the focal length")
    if n_views < 2 * opts.min_views:
        advice.append(f"only {n_views} usable views: 15-30 varied views give a more reliable calibration")
    return advice


def write_stereo_calibration(result: StereoCalibrationResult, out_dir: str | Path) -> dict[str, Path]:
    """Write ``<left name>.yaml``, ``<right name>.yaml`` (camera_info) and ``stereo_report.json`` into
    ``out_dir``; returns the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"left": out / f"{result.left.camera_name}.yaml", "right": out / f"{result.right.camera_name}.yaml",
             "report": out / "stereo_report.json"}
    save_camera_info(result.left, paths["left"])
    save_camera_info(result.right, paths["right"])
    paths["report"].write_text(json.dumps(result.report_dict(), indent=2) + "\n")
    return paths


def format_stereo_report(result: StereoCalibrationResult) -> str:
    """A human-readable summary of ``result`` (what the CLI prints)."""
    lines = []
    for tag, info, rms, cov in (("left", result.left, result.rms_left_px, result.coverage_left),
                                ("right", result.right, result.rms_right_px, result.coverage_right)):
        K = info.K
        lines.append(f"{tag:5s} fx {K[0, 0]:.2f} fy {K[1, 1]:.2f} cx {K[0, 2]:.2f} cy {K[1, 2]:.2f}  "
                     f"D {np.round(info.D, 5).tolist()}  RMS {rms:.3f} px  coverage {cov:.0%}")
    lines.append(f"stereo baseline {result.baseline_m * 1000:.2f} mm  T {np.round(result.T, 5).tolist()} m  "
                 f"RMS {result.rms_stereo_px:.3f} px  rectified f {result.left.P[0, 0]:.2f} px")
    lines.append(f"epipolar check: |v_left - v_right| RMS {result.epipolar_rms_px:.3f} px, "
                 f"max {result.epipolar_max_px:.3f} px")
    lines.append("views:")
    for v in result.views:
        errs = " ".join(f"{k} {e:.3f}" for k, e in (("L", v.error_left_px), ("R", v.error_right_px),
                                                     ("stereo", v.error_stereo_px)) if e is not None)
        status = f"REJECTED: {v.rejected}" if v.rejected else "ok"
        lines.append(f"  {v.name:20s} corners {v.corners_left:3d}/{v.corners_right:3d}  {errs:32s} {status}")
    for a in result.advice:
        lines.append(f"advice: {a}")
    return "\n".join(lines)
