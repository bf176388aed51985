"""Ground-truth survey: ArUco markers at the symptoms, triangulated by the stereo rig from several arm poses.

For each capture (raw left and right images plus ``T_map_cam`` = forward kinematics of the joint state to
the raw left optical frame):

1. ArUco markers (DICT_4X4_50 by default, 5 cm codes, UPSTREAM.md §10) are detected in both raw images
   (``cv2.aruco.ArucoDetector``, sub-pixel corners);
2. the four corners of each marker seen in both are rectified (``StereoModel.rectify_points``) and
   triangulated with the rectified projections P_left, P_right (``cv2.triangulatePoints``) in the
   rectified left frame; a sighting is rejected if a corner's rows differ by more than
   ``max_row_error_px`` (a mismatch) or its mean edge length is off the marker size by more than
   ``max_size_error`` (a wrong ``--marker-mm`` or a bad triangulation);
3. the marker centre (mean of the 4 corners: the centre of a square) is mapped to the map frame:
   ``p_map = T_map_cam T_left_leftrect p_rect``.

Sightings of a marker are fused robustly: the component-wise median, then sightings farther than
``outlier_mm`` from it are dropped and the rest averaged. The spread (RMS distance of the kept sightings to
the fused position) is reported per marker.

Classes: marker id -> class id by ``class_overrides`` (id -> class), else ids below ``crook_ids_below``
are shepherd's crooks (0) and the rest cankers (1) -- the paper's worlds number crooks first
(UPSTREAM.md §10; the lab tree's crooks are ids 0-6, so set ``crook_ids_below = 7`` there).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from calib.board import aruco_dictionary, dictionary_name
from calib.charuco import to_gray, visible_dictionary
from calib.errors import CalibrationFailed
from calib.ground_truth import CLASS_NAMES, DEFAULT_FRAME_ID, GroundTruth, GTMarker
from calib.stereo_model import StereoModel


@dataclass
class MarkerSurveyOptions:
    """Options of ``calib markers`` (TOML section ``[calib.markers]``)."""

    #: Side of the black marker code (m); the paper's plates are 5 cm codes with a 5 mm white border.
    marker_m: float = 0.05
    #: ArUco dictionary of the markers.
    dictionary: str = "DICT_4X4_50"
    #: Marker ids below this are shepherd's crooks (class 0), the others cankers (class 1) ...
    crook_ids_below: int = 6
    #: ... unless listed here: marker id (as a string, TOML keys are strings) -> class id (0 or 1).
    class_overrides: dict[str, int] = field(default_factory=dict)
    #: A corner pair whose rectified rows differ by more than this is a mismatch (px, full resolution).
    max_row_error_px: float = 2.0
    #: Triangulated edge length must be within this fraction of marker_m.
    max_size_error: float = 0.15
    #: Sightings farther than this from the camera are ignored (m): depth error grows with Z^2.
    max_range_m: float = 1.5
    #: Sightings farther than this from a marker's median position are outliers (mm).
    outlier_mm: float = 20.0
    #: Markers seen in fewer captures than this are listed as unconfirmed and left out of the GT: one
    #: sighting has no spread to judge it by (a misdetection or a bad joint state goes unnoticed).
    min_sightings: int = 2
    #: Frame of the written GT positions (the map frame = robot base footprint).
    frame_id: str = DEFAULT_FRAME_ID

    def __post_init__(self) -> None:
        if not self.marker_m > 0:
            raise ValueError(f"marker_m: must be > 0, got {self.marker_m}")
        self.dictionary = dictionary_name(self.dictionary)
        if self.crook_ids_below < 0:
            raise ValueError(f"crook_ids_below: must be >= 0, got {self.crook_ids_below}")
        clean = {}
        for k, v in dict(self.class_overrides).items():
            try:
                kid = int(k)
            except (TypeError, ValueError):
                raise ValueError(f"class_overrides: keys must be marker ids, got {k!r}") from None
            if v not in CLASS_NAMES:
                raise ValueError(f"class_overrides.{k}: must be one of {sorted(CLASS_NAMES)}, got {v!r}")
            clean[str(kid)] = int(v)
        self.class_overrides = clean
        for name in ("max_row_error_px", "max_size_error", "max_range_m", "outlier_mm"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: must be > 0, got {getattr(self, name)}")
        if self.min_sightings < 1:
            raise ValueError(f"min_sightings: must be >= 1, got {self.min_sightings}")

    def class_of(self, marker_id: int) -> int:
        """Class id of a marker id (overrides, else the crook_ids_below rule)."""
        if str(marker_id) in self.class_overrides:
            return self.class_overrides[str(marker_id)]
        return 0 if marker_id < self.crook_ids_below else 1


@dataclass(frozen=True)
class MarkerSighting:
    """One marker triangulated in one capture: centre in the map frame (m), mean edge (m), range (m)."""

    marker_id: int
    capture: str
    position_map: np.ndarray
    edge_m: float
    range_m: float


@dataclass(frozen=True)
class FusedMarker:
    """A marker's fused position (map frame, m), its class, and the spread of its sightings (mm)."""

    marker_id: int
    class_id: int
    position: np.ndarray
    n_sightings: int
    n_outliers: int
    spread_mm: float
    max_deviation_mm: float


@dataclass
class MarkerSurveyResult:
    ground_truth: GroundTruth
    markers: list[FusedMarker]
    sightings: list[MarkerSighting]
    rejected: list[str] = field(default_factory=list)
    too_few: dict[int, int] = field(default_factory=dict)


class ArucoMarkerDetector:
    """ArUco markers of one dictionary in an image, with sub-pixel corners."""

    def __init__(self, dictionary: str = "DICT_4X4_50"):
        dp = cv2.aruco.DetectorParameters()
        dp.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
        self._det = cv2.aruco.ArucoDetector(aruco_dictionary(dictionary), dp, cv2.aruco.RefineParameters())

    def detect(self, image: np.ndarray) -> dict[int, np.ndarray]:
        """marker id -> corners (4,2) in raw pixels (OpenCV order: top-left, top-right, bottom-right,
        bottom-left of the code). A marker id seen twice in one image is ambiguous and left out."""
        corners, ids, _ = self._det.detectMarkers(to_gray(image))
        if ids is None:
            return {}
        ids = np.asarray(ids).ravel().tolist()
        out = {}
        for i, c in zip(ids, corners):
            if ids.count(i) == 1:
                out[int(i)] = np.asarray(c, np.float64).reshape(4, 2)
        return out


def triangulate_markers(left: np.ndarray, right: np.ndarray, stereo: StereoModel, T_map_cam: np.ndarray,
                        opts: MarkerSurveyOptions, detector: ArucoMarkerDetector | None = None,
                        capture: str = "<capture>") -> tuple[list[MarkerSighting], list[str]]:
    """Sightings of every marker seen in both raw images of one capture (module docstring, steps 1-3),
    and the reasons for markers rejected in this capture."""
    for which, img in (("left", left), ("right", right)):
        if (img.shape[1], img.shape[0]) != stereo.size:
            raise CalibrationFailed(capture, "image size", f"{which} image is {img.shape[1]}x{img.shape[0]}, the "
                                    f"stereo calibration is for {stereo.width}x{stereo.height}")
    det = detector or ArucoMarkerDetector(opts.dictionary)
    ml, mr = det.detect(left), det.detect(right)
    Pl = stereo.rectified_projection("left")
    Pr = stereo.rectified_projection("right")
    sightings, rejected = [], []
    for mid in sorted(set(ml) & set(mr)):
        ul = stereo.rectify_points(ml[mid], "left")
        ur = stereo.rectify_points(mr[mid], "right")
        row_err = np.abs(ul[:, 1] - ur[:, 1]).max()
        if row_err > opts.max_row_error_px:
            rejected.append(f"{capture}: marker {mid}: rectified rows differ by {row_err:.1f} px "
                            f"(> {opts.max_row_error_px}); not the same corners or a bad stereo calibration")
            continue
        X = cv2.triangulatePoints(Pl, Pr, ul.T.astype(np.float64), ur.T.astype(np.float64))
        pts = (X[:3] / X[3]).T  # (4,3) in the rectified left frame
        if np.any(pts[:, 2] <= 0):
            rejected.append(f"{capture}: marker {mid}: triangulated behind the camera")
            continue
        edge = float(np.mean(np.linalg.norm(pts - np.roll(pts, -1, axis=0), axis=1)))
        centre_rect = pts.mean(axis=0)
        rng = float(np.linalg.norm(centre_rect))
        if abs(edge / opts.marker_m - 1.0) > opts.max_size_error:
            rejected.append(f"{capture}: marker {mid}: triangulated edge {edge * 1e3:.1f} mm vs marker_m "
                            f"{opts.marker_m * 1e3:.1f} mm (wrong --marker-mm, or a bad calibration)")
            continue
        if rng > opts.max_range_m:
            rejected.append(f"{capture}: marker {mid}: {rng:.2f} m away (> max_range_m {opts.max_range_m})")
            continue
        p_left = stereo.T_left_leftrect[:3, :3] @ centre_rect + stereo.T_left_leftrect[:3, 3]
        T = np.asarray(T_map_cam, np.float64)
        p_map = T[:3, :3] @ p_left + T[:3, 3]
        sightings.append(MarkerSighting(mid, capture, p_map, edge, rng))
    for mid in sorted(set(ml) ^ set(mr)):
        rejected.append(f"{capture}: marker {mid}: seen by the {'left' if mid in ml else 'right'} camera only")
    return sightings, rejected


def fuse_sightings(sightings: list[MarkerSighting], opts: MarkerSurveyOptions) -> list[FusedMarker]:
    """One fused position per marker id (median, outlier rejection at ``outlier_mm``, mean of the rest)."""
    by_id: dict[int, list[np.ndarray]] = {}
    for s in sightings:
        by_id.setdefault(s.marker_id, []).append(s.position_map)
    fused = []
    for mid in sorted(by_id):
        P = np.array(by_id[mid])
        med = np.median(P, axis=0)
        keep = np.linalg.norm(P - med, axis=1) <= opts.outlier_mm / 1e3
        if not keep.any():
            keep[:] = True
        mean = P[keep].mean(axis=0)
        d = np.linalg.norm(P[keep] - mean, axis=1) * 1e3
        fused.append(FusedMarker(mid, opts.class_of(mid), mean, int(keep.sum()), int((~keep).sum()),
                                 float(np.sqrt(np.mean(d ** 2))), float(d.max())))
    return fused


def survey_markers(captures: list[tuple[str, np.ndarray, np.ndarray, np.ndarray]], stereo: StereoModel,
                   opts: MarkerSurveyOptions | None = None, source: str = "<captures>") -> MarkerSurveyResult:
    """Ground truth from ``captures`` of (name, raw left, raw right, T_map_cam (4,4)). Raises
    CalibrationFailed when there are no captures or no marker was triangulated in any of them."""
    opts = opts or MarkerSurveyOptions()
    if not captures:
        raise CalibrationFailed(source, "input", "no stereo captures")
    det = ArucoMarkerDetector(opts.dictionary)
    sightings, rejected = [], []
    for name, left, right, T in captures:
        s, rej = triangulate_markers(left, right, stereo, T, opts, det, capture=name)
        sightings += s
        rejected += rej
    if not sightings:
        other = None if rejected else visible_dictionary(to_gray(captures[0][1]), exclude=opts.dictionary)
        raise CalibrationFailed(source, "markers", f"no {opts.dictionary} marker triangulated in {len(captures)} "
                                f"captures" + (f"; rejected: {'; '.join(rejected[:5])}" if rejected else
                                               ": no marker seen by both cameras")
                                + (f"; {other[1]} markers of {other[0]} are in view: pass --dictionary {other[0]}"
                                   if other else ""))
    fused = fuse_sightings(sightings, opts)
    kept = [f for f in fused if f.n_sightings >= opts.min_sightings]
    too_few = {f.marker_id: f.n_sightings for f in fused if f.n_sightings < opts.min_sightings}
    if not kept:
        raise CalibrationFailed(source, "markers", f"no marker seen in {opts.min_sightings} or more captures "
                                f"(unconfirmed: {', '.join(f'{k} ({n}x)' for k, n in too_few.items())}): capture "
                                f"each marker from several poses (min_sightings {opts.min_sightings})")
    gt = GroundTruth(opts.frame_id, tuple(GTMarker(f.marker_id, f.class_id, f.position) for f in kept))
    return MarkerSurveyResult(gt, kept, sightings, rejected, too_few)


def class_map_text(opts: MarkerSurveyOptions, ids: list[int] | None = None) -> str:
    """The marker id -> class map as applied: the rule, the overrides, and the class of each of ``ids``."""
    rule = (f"class map: ids < {opts.crook_ids_below} -> {CLASS_NAMES[0]} (0), other ids -> {CLASS_NAMES[1]} (1)")
    if opts.class_overrides:
        rule += "; overrides: " + ", ".join(f"{k} -> {CLASS_NAMES[v]} ({v})"
                                            for k, v in sorted(opts.class_overrides.items(), key=lambda kv: int(kv[0])))
    if ids:
        by_class: dict[int, list[int]] = {}
        for i in sorted(ids):
            by_class.setdefault(opts.class_of(i), []).append(i)
        rule += "; applied: " + "; ".join(f"{CLASS_NAMES[c]}: {', '.join(map(str, v))}"
                                          for c, v in sorted(by_class.items()))
    return rule


def marker_report_dict(res: MarkerSurveyResult, opts: MarkerSurveyOptions, warnings: list[str] | None = None
                       ) -> dict:
    """The JSON report: fused markers (map frame, m; spread mm), unconfirmed markers, every sighting per
    capture, every rejected sighting with its reason, the class map as applied, and warnings."""
    f = lambda v: round(float(v), 6)  # noqa: E731
    return {
        "frame_id": opts.frame_id, "dictionary": opts.dictionary, "marker_mm": f(opts.marker_m * 1e3),
        "min_sightings": opts.min_sightings, "class_map": class_map_text(opts, [m.marker_id for m in res.markers]),
        "markers": [{"id": m.marker_id, "class_id": m.class_id, "class": CLASS_NAMES[m.class_id],
                     "position_m": [f(v) for v in m.position], "sightings": m.n_sightings, "outliers": m.n_outliers,
                     "spread_mm": f(m.spread_mm), "max_deviation_mm": f(m.max_deviation_mm)} for m in res.markers],
        "unconfirmed": {str(k): n for k, n in res.too_few.items()},
        "sightings": [{"id": s.marker_id, "capture": s.capture, "position_m": [f(v) for v in s.position_map],
                       "edge_mm": f(s.edge_m * 1e3), "range_m": f(s.range_m)} for s in res.sightings],
        "rejected": list(res.rejected), "warnings": list(warnings or []),
    }


def format_marker_report(res: MarkerSurveyResult) -> str:
    """Per-marker table: id, class, fused position, sightings, outliers, spread."""
    lines = [f"{'id':>4s} {'class':16s} {'x':>9s} {'y':>9s} {'z':>9s} (m)  sightings  outliers  spread mm (RMS / max)"]
    for f in res.markers:
        x, y, z = f.position
        lines.append(f"{f.marker_id:4d} {CLASS_NAMES[f.class_id]:16s} {x:9.4f} {y:9.4f} {z:9.4f}      "
                     f"{f.n_sightings:5d}  {f.n_outliers:8d}  {f.spread_mm:7.2f} / {f.max_deviation_mm:.2f}")
    for mid, n in res.too_few.items():
        lines.append(f"marker {mid}: UNCONFIRMED: seen in {n} capture(s) only, left out of the ground truth "
                     f"(capture it from more poses)")
    for r in res.rejected:
        lines.append(f"rejected: {r}")
    return "\n".join(lines)
