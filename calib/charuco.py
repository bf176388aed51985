"""ChArUco board detection with OpenCV 5's object API (``cv2.aruco.CharucoDetector``; the legacy
``detectMarkers`` / ``interpolateCornersCharuco`` are gone, PERCEPTION.md §3.2).

A detection that finds markers of the board's dictionary but no consistent chessboard corners, or marker
ids the board does not have, is reported as "a board of other dimensions" instead of a silent empty view;
when the other chessboard pattern (legacy, OpenCV <= 4.5, vs current) fits, the error says so. When no
marker of the board's dictionary is seen, the other predefined dictionaries are tried and the error names
the one whose markers are in view.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

import dataclasses

from calib.board import DICTIONARIES, BoardSpec, make_charuco_board
from calib.errors import CalibrationFailed


@dataclass(frozen=True)
class CharucoView:
    """Board corners found in one image: ``ids`` (N,) ChArUco corner ids, ``image_points`` (N,2) raw pixels
    (sub-pixel), ``object_points`` (N,3) the same corners in the board frame (m); ``marker_ids`` the ArUco ids
    seen; ``image_size`` (width, height)."""

    ids: np.ndarray
    image_points: np.ndarray
    object_points: np.ndarray
    marker_ids: np.ndarray
    image_size: tuple[int, int]

    def __len__(self) -> int:
        return len(self.ids)


def to_gray(img: np.ndarray) -> np.ndarray:
    """Grey uint8 view of an RGB (camera order) or grey image."""
    img = np.asarray(img)
    if img.ndim == 3 and img.shape[2] == 3:
        return cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
    if img.ndim == 3 and img.shape[2] == 1:
        return img[:, :, 0]
    if img.ndim != 2:
        raise ValueError(f"image: expected HxW or HxWx3, got shape {img.shape}")
    return img


class CharucoBoardDetector:
    """Finds the ChArUco board of ``spec`` in images (``detect``), with sub-pixel corners."""

    def __init__(self, spec: BoardSpec):
        self.spec = spec
        self.board = make_charuco_board(spec)
        cp = cv2.aruco.CharucoParameters()
        cp.tryRefineMarkers = True
        dp = cv2.aruco.DetectorParameters()
        dp.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
        self._detector = cv2.aruco.CharucoDetector(self.board, cp, dp, cv2.aruco.RefineParameters())
        self._board_marker_ids = set(int(i) for i in np.asarray(self.board.getIds()).ravel())
        self._seen_dictionary: str | None = None  # the other dictionary found in an earlier image, tried first

    def detect(self, image: np.ndarray, source: str = "<image>", min_corners: int = 1) -> CharucoView:
        """The board in ``image``; raises CalibrationFailed (naming ``source``) when no board is found, when
        the markers seen belong to a board of other dimensions, or when fewer than ``min_corners`` corners
        are found."""
        gray = to_gray(image)
        ch_corners, ch_ids, m_corners, m_ids = self._detector.detectBoard(gray)
        marker_ids = np.zeros(0, np.int64) if m_ids is None else np.asarray(m_ids).reshape(-1).astype(np.int64)
        n = 0 if ch_ids is None else len(ch_ids)
        size = (gray.shape[1], gray.shape[0])
        if len(marker_ids) == 0:
            other = visible_dictionary(gray, exclude=self.spec.dictionary, first=self._seen_dictionary)
            if other is not None:
                self._seen_dictionary = other[0]
                family = other[0].rpartition("_")[0] if other[0][-1].isdigit() else other[0]
                larger = f" (or a larger {family} one)" if family != other[0] else ""
                raise CalibrationFailed(source, "board detection",
                                        f"no ArUco marker of {self.spec.dictionary} found, but {other[1]} markers of "
                                        f"{other[0]}{larger} are in view: pass --dictionary {other[0]} (or set "
                                        f"[calib.board] dictionary)")
            raise CalibrationFailed(source, "board detection",
                                    f"no ArUco marker of {self.spec.dictionary} found: no board in view "
                                    f"(expected {self.spec.describe()})")
        foreign = sorted(set(marker_ids.tolist()) - self._board_marker_ids)
        if foreign:
            raise CalibrationFailed(source, "board detection",
                                    f"marker ids {foreign} do not exist on a {self.spec.squares_x}x"
                                    f"{self.spec.squares_y} board (ids 0..{self.spec.n_markers - 1}): "
                                    f"a board of other dimensions? check --squares")
        if n == 0 and len(marker_ids) >= 4:
            raise CalibrationFailed(source, "board detection",
                                    f"{len(marker_ids)} markers found but no chessboard corner fits a "
                                    f"{self.spec.describe()}: " + self._other_pattern_hint(gray))
        if n < max(1, min_corners):
            raise CalibrationFailed(source, "board detection",
                                    f"only {n} board corners found (need {max(1, min_corners)}); "
                                    f"board too far, too oblique, blurred or mostly outside the image")
        ids = np.asarray(ch_ids).reshape(-1).astype(np.int64)
        pts = np.asarray(ch_corners, np.float64).reshape(-1, 2)
        obj, _img = self.board.matchImagePoints(ch_corners, ch_ids)
        obj = np.asarray(obj, np.float64).reshape(-1, 3)
        self._check_geometry(ids, pts, obj, source)
        return CharucoView(ids, pts, obj, marker_ids, size)

    def _other_pattern_hint(self, gray: np.ndarray) -> str:
        """What to check when markers are seen but no corner fits: the other chessboard pattern (legacy or
        not) if a board with it finds corners, else the board's dimensions."""
        other = dataclasses.replace(self.spec, legacy_pattern=not self.spec.legacy_pattern)
        det = cv2.aruco.CharucoDetector(make_charuco_board(other))
        ch_corners, ch_ids, _mc, _mi = det.detectBoard(gray)
        if ch_ids is not None and len(ch_ids) >= 4:
            return ("the board is drawn in the legacy (OpenCV <= 4.5) pattern: pass --legacy-pattern"
                    if other.legacy_pattern else "the board is drawn in the current (OpenCV >= 4.6) pattern, not "
                    "the legacy one: leave out --legacy-pattern")
        return "a board of other dimensions or marker size? check --squares / --square-mm / --marker-mm"

    def _check_geometry(self, ids: np.ndarray, pts: np.ndarray, obj: np.ndarray, source: str) -> None:
        """A board with other square/marker proportions can still yield interpolated corners; a homography
        from board to image that leaves corners far off (beyond lens distortion) exposes it."""
        if len(ids) < 8:
            return
        H, _ = cv2.findHomography(obj[:, :2], pts, 0)
        if H is None:
            return
        proj = cv2.perspectiveTransform(obj[:, :2].reshape(-1, 1, 2), H).reshape(-1, 2)
        spread = np.linalg.norm(pts - pts.mean(0), axis=1).max()
        err = np.linalg.norm(proj - pts, axis=1)
        if np.median(err) > 0.1 * spread:
            raise CalibrationFailed(source, "board detection",
                                    f"corners do not lie on a planar {self.spec.describe()} (median homography "
                                    f"error {np.median(err):.1f} px): a board of other dimensions?")

    def try_detect(self, image: np.ndarray, source: str = "<image>", min_corners: int = 1
                   ) -> tuple[CharucoView | None, str | None]:
        """(view, None) or (None, reason) instead of raising for images without a usable board."""
        try:
            return self.detect(image, source, min_corners), None
        except CalibrationFailed as e:
            return None, e.problem


def _family(name: str) -> str:
    """DICT_5X5_100 -> DICT_5X5; a dictionary without sizes (DICT_APRILTAG_36h11) is its own family."""
    head, _, size = name.rpartition("_")
    return head if size.isdigit() else name


def visible_dictionary(gray: np.ndarray, exclude: str = "", min_markers: int = 3, first: str | None = None
                       ) -> tuple[str, int] | None:
    """(name, count) of the predefined ArUco dictionary with the most markers (at least ``min_markers``) in
    ``gray`` that ``exclude`` does not hold (its family's larger dictionaries count): each family (4X4, 5X5,
    ..., APRILTAG_36h11, ARUCO_ORIGINAL) is searched with its largest dictionary, and the smallest one
    holding every id seen is named (OpenCV's smaller predefined dictionaries are the first ids of the
    larger). ``first``'s family is tried first and, if it has enough markers, alone. None if no family has
    enough."""
    families: dict[str, list[tuple[int, str]]] = {}
    for name in DICTIONARIES:
        if name[-3:] != name[-3:].lower() and name[:-3] + name[-3:].lower() in DICTIONARIES:
            continue  # OpenCV's upper-case AprilTag aliases (DICT_APRILTAG_36H11 = DICT_APRILTAG_36h11)
        size = name.rpartition("_")[2]
        families.setdefault(_family(name), []).append((int(size) if size.isdigit() else 0, name))
    order = sorted(families, key=lambda f: f != (_family(first) if first else None))
    best = None
    params = cv2.aruco.DetectorParameters()
    for family in order:
        members = families[family]
        if best is not None and first and _family(best[0]) == _family(first):
            break  # the dictionary of an earlier image is in view again
        largest = max(members)[1]
        _c, ids, _r = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(DICTIONARIES[largest]),
                                              params).detectMarkers(gray)
        if ids is None or len(ids) < min_markers:
            continue
        top = int(np.max(ids))
        ex_size = exclude.rpartition("_")[2]
        if family == _family(exclude) and (not ex_size.isdigit() or top < int(ex_size)):
            continue  # ids ``exclude`` holds: not another dictionary
        fits = [(size, n) for size, n in sorted(members) if size == 0 or top < size]
        name = fits[0][1] if fits else largest
        if best is None or len(ids) > best[1]:
            best = (name, int(len(ids)))
    return best
