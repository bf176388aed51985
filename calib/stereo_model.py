"""Rectified stereo pair model: rectification maps (built once), rectify + resize, rectified intrinsics.

Frames (all optical: z forward, x right, y down):
- ``left`` / ``right``: the raw optical frames of the two cameras (the hand-eye calibration gives
  ``T_flange_left``);
- ``leftrect`` / ``rightrect``: the rectified frames, ``x_rect = R x_raw`` with each camera's R. The two
  rectified frames differ by a pure translation of ``baseline_m`` along +x: ``p_rightrect = p_leftrect - [B,0,0]``.

Back-projection of rectified pixels must use the rectified projection P (scaled to the processing
resolution), never the raw K: the paper's code used K (UPSTREAM.md §9.17), a ~75 px principal-point error.

Resizing convention: pixel centres are at integer coordinates and OpenCV's ``resize`` maps the centre of
destination pixel u' to source ``(u' + 0.5) / s - 0.5``, so the scaled intrinsics are
``f' = s f`` and ``c' = s (c + 0.5) - 0.5`` (per axis; sx and sy may differ).
"""
from __future__ import annotations

import threading
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from calib.camera_info import RIG_LEFT, RIG_RIGHT, CalibrationError, CameraInfo, load_camera_info

_REL_TOL = 1e-6


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of a rectified (undistorted) image of ``width`` x ``height`` px; focal lengths and
    principal point in px."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    @property
    def K(self) -> np.ndarray:
        """3x3 camera matrix [[fx,0,cx],[0,fy,cy],[0,0,1]]."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def back_project(self, u: np.ndarray, v: np.ndarray, z_m: np.ndarray) -> np.ndarray:
        """Points (N,3) in the rectified camera frame, metres: X = (u - cx) Z / fx, Y = (v - cy) Z / fy."""
        u, v, z = (np.asarray(a, dtype=np.float64) for a in (u, v, z_m))
        return np.stack([(u - self.cx) * z / self.fx, (v - self.cy) * z / self.fy, z], axis=-1)

    def project(self, points: np.ndarray) -> np.ndarray:
        """Pixels (N,2) of points (N,3) given in this rectified camera's frame: u = fx X/Z + cx, v = fy Y/Z + cy."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        return np.stack([self.fx * p[:, 0] / p[:, 2] + self.cx, self.fy * p[:, 1] / p[:, 2] + self.cy], axis=-1)


def _rigid(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


class StereoModel:
    """A calibrated horizontal stereo pair (left is the reference camera).

    ``baseline_m`` is taken from the right camera's P: ``B = -P_r[0,3] / P_r[0,0]`` (0.06040 m for the rig).
    The rectification maps for the full resolution are built once in the constructor; maps for label
    images at other sizes are built on first use and cached. Thread-safe.
    """

    def __init__(self, left: CameraInfo, right: CameraInfo):
        self.left = left
        self.right = right
        self._check_pair()
        Pr = right.P
        self.baseline_m: float = float(-Pr[0, 3] / Pr[0, 0])
        self.width, self.height = left.width, left.height
        # Rectified frames differ by +B along x (right camera sits at +x of the left).
        t = np.array([self.baseline_m, 0.0, 0.0])
        self.T_left_leftrect: np.ndarray = _rigid(left.R.T, np.zeros(3))
        """Maps points in the rectified left frame to the raw left optical frame."""
        self.T_right_rightrect: np.ndarray = _rigid(right.R.T, np.zeros(3))
        """Maps points in the rectified right frame to the raw right optical frame."""
        self.T_leftrect_rightrect: np.ndarray = _rigid(np.eye(3), t)
        """Maps points in the rectified right frame to the rectified left frame (pure x translation)."""
        self.T_left_right: np.ndarray = self.T_left_leftrect @ self.T_leftrect_rightrect @ np.linalg.inv(
            self.T_right_rightrect)
        """Maps points in the raw right optical frame to the raw left optical frame (the stereo extrinsics)."""
        self._lock = threading.Lock()
        self._maps = {
            "left": self._build_maps(left, self.size, cv2.CV_16SC2),
            "right": self._build_maps(right, self.size, cv2.CV_16SC2),
        }
        self._label_maps: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}

    # ------------------------------------------------------------------ construction helpers
    def _check_pair(self) -> None:
        l, r = self.left, self.right
        src = f"{l.source or l.camera_name} + {r.source or r.camera_name}"
        if l.size != r.size:
            raise CalibrationError(src, "image_width/image_height",
                                   f"left is {l.width}x{l.height}, right is {r.width}x{r.height}; must match")
        Pl, Pr = l.P, r.P
        for (i, j), what in (((0, 0), "fx"), ((1, 1), "fy"), ((0, 2), "cx"), ((1, 2), "cy")):
            if not np.isclose(Pl[i, j], Pr[i, j], rtol=_REL_TOL, atol=1e-9):
                raise CalibrationError(src, "projection_matrix",
                                       f"rectified {what} differs between left ({Pl[i, j]}) and right ({Pr[i, j]}); "
                                       f"not a rectified pair")
        if Pl[0, 3] != 0 or Pl[1, 3] != 0:
            raise CalibrationError(l.source or l.camera_name, "projection_matrix",
                                   f"left camera must have Tx = Ty = 0, got Tx={Pl[0, 3]}, Ty={Pl[1, 3]}")
        if Pr[1, 3] != 0:
            raise CalibrationError(r.source or r.camera_name, "projection_matrix",
                                   f"vertical stereo (Ty = {Pr[1, 3]}) is not supported")
        if not Pr[0, 3] < 0:
            raise CalibrationError(r.source or r.camera_name, "projection_matrix",
                                   f"right camera Tx = -fx*baseline must be < 0, got {Pr[0, 3]} "
                                   f"(left and right swapped?)")

    @staticmethod
    def _build_maps(info: CameraInfo, size: tuple[int, int], m1type: int,
                    P: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        newP = info.P[:3, :3] if P is None else P
        if info.distortion_model == "equidistant":
            return cv2.fisheye.initUndistortRectifyMap(info.K, info.D, info.R, newP, size, m1type)
        return cv2.initUndistortRectifyMap(info.K, info.D, info.R, newP, size, m1type)

    # ------------------------------------------------------------------ intrinsics
    @property
    def size(self) -> tuple[int, int]:
        """Full (calibration) resolution (width, height) in px."""
        return (self.width, self.height)

    def scale_factors(self, width: int | None = None, height: int | None = None) -> tuple[float, float]:
        """(sx, sy) = (width / W, height / H) from the calibration resolution to a processing resolution."""
        w = self.width if width is None else int(width)
        h = self.height if height is None else int(height)
        if w <= 0 or h <= 0:
            raise ValueError(f"processing size: must be positive, got {w}x{h}")
        return w / self.width, h / self.height

    def rectified_intrinsics(self, width: int | None = None, height: int | None = None) -> Intrinsics:
        """Intrinsics of the rectified left image resized to ``width`` x ``height`` (default: full size),
        from the rectified P: fx' = sx P[0,0], fy' = sy P[1,1], cx' = sx (P[0,2] + 0.5) - 0.5, likewise cy'.
        The same intrinsics hold for the rectified right image (rectified pair)."""
        sx, sy = self.scale_factors(width, height)
        P = self.left.P
        w = self.width if width is None else int(width)
        h = self.height if height is None else int(height)
        return Intrinsics(fx=float(sx * P[0, 0]), fy=float(sy * P[1, 1]),
                          cx=float(sx * (P[0, 2] + 0.5) - 0.5), cy=float(sy * (P[1, 2] + 0.5) - 0.5),
                          width=w, height=h)

    def rectified_projection(self, which: str = "left", width: int | None = None,
                             height: int | None = None) -> np.ndarray:
        """The 3x4 rectified projection matrix of ``which`` camera scaled to the processing resolution
        (Tx scales with fx: Tx' = -fx' B)."""
        k = self.rectified_intrinsics(width, height)
        P = np.zeros((3, 4))
        P[:3, :3] = k.K
        if which == "right":
            P[0, 3] = -k.fx * self.baseline_m
        elif which != "left":
            raise ValueError(f"which: must be 'left' or 'right', got {which!r}")
        return P

    def depth_from_disparity(self, disparity_px: np.ndarray, width: int | None = None,
                             height: int | None = None) -> np.ndarray:
        """Depth Z (m) along the rectified left optical axis from disparity in px of an image at the
        processing resolution: Z = fx' B / d (NaN where d <= 0)."""
        d = np.asarray(disparity_px, dtype=np.float64)
        fx = self.rectified_intrinsics(width, height).fx
        with np.errstate(divide="ignore", invalid="ignore"):
            z = fx * self.baseline_m / d
        return np.where(d > 0, z, np.nan)

    # ------------------------------------------------------------------ rectification
    def rectify_points(self, uv_raw: np.ndarray, which: str = "left", width: int | None = None,
                       height: int | None = None) -> np.ndarray:
        """Rectified pixel coordinates (N,2), at the processing resolution, of raw (distorted) pixels (N,2)."""
        info = {"left": self.left, "right": self.right}.get(which)
        if info is None:
            raise ValueError(f"which: must be 'left' or 'right', got {which!r}")
        pts = np.asarray(uv_raw, dtype=np.float64).reshape(-1, 1, 2)
        P = self.rectified_projection(which, width, height)
        if info.distortion_model == "equidistant":
            out = cv2.fisheye.undistortPoints(pts, info.K, info.D, R=info.R, P=P)
        else:
            out = cv2.undistortPoints(pts, info.K, info.D, R=info.R, P=P)
        return out.reshape(-1, 2)

    def project_raw(self, points_left: np.ndarray, which: str = "left") -> np.ndarray:
        """Raw (distorted) pixels (N,2) of points (N,3) given in the raw LEFT optical frame, seen by ``which``
        camera through its K and D (what the sensor records)."""
        p = np.asarray(points_left, dtype=np.float64).reshape(-1, 3)
        if which == "left":
            info, T = self.left, np.eye(4)
        elif which == "right":
            info, T = self.right, np.linalg.inv(self.T_left_right)
        else:
            raise ValueError(f"which: must be 'left' or 'right', got {which!r}")
        rvec, _ = cv2.Rodrigues(T[:3, :3])
        tvec = T[:3, 3].copy()
        if info.distortion_model == "equidistant":
            out, _ = cv2.fisheye.projectPoints(p.reshape(-1, 1, 3), rvec, tvec, info.K, info.D)
        else:
            out, _ = cv2.projectPoints(p, rvec, tvec, info.K, info.D)
        return out.reshape(-1, 2)

    @staticmethod
    def _resize(img: np.ndarray, size: tuple[int, int]) -> np.ndarray:
        if (img.shape[1], img.shape[0]) == tuple(size):
            return img
        shrinking = size[0] < img.shape[1] or size[1] < img.shape[0]
        # INTER_AREA averages the source pixels a destination pixel covers: no aliasing when shrinking.
        return cv2.resize(img, size, interpolation=cv2.INTER_AREA if shrinking else cv2.INTER_LINEAR)

    def _check_image(self, img: np.ndarray, which: str) -> None:
        if not isinstance(img, np.ndarray) or img.ndim not in (2, 3):
            raise ValueError(f"{which} image: expected an HxW or HxWxC array, got {type(img).__name__} "
                             f"{getattr(img, 'shape', '')}")
        if (img.shape[1], img.shape[0]) != self.size:
            raise ValueError(f"{which} image: expected {self.width}x{self.height} (the calibration size), "
                             f"got {img.shape[1]}x{img.shape[0]}")

    def rectify(self, img: np.ndarray, which: str = "left", size: tuple[int, int] | None = None) -> np.ndarray:
        """Rectify one raw image of ``which`` camera (bilinear remap with the prebuilt maps), then resize to
        ``size = (w, h)`` (area-averaged when shrinking)."""
        self._check_image(img, which)
        m1, m2 = self._maps[which]
        out = cv2.remap(img, m1, m2, interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
        return self._resize(out, tuple(size)) if size is not None else out

    def rectify_pair(self, left: np.ndarray, right: np.ndarray,
                     size: tuple[int, int] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Rectified (left, right) images at ``size = (w, h)`` (default: full size); rows correspond:
        a 3D point appears on the same row v in both. Use :meth:`rectified_intrinsics` with the same size."""
        return self.rectify(left, "left", size), self.rectify(right, "right", size)

    def rectify_labels(self, label_img: np.ndarray, size: tuple[int, int] | None = None) -> np.ndarray:
        """Rectify a LEFT-camera label image (instance/class ids of the raw image) straight to ``size`` with
        nearest-neighbour sampling (labels are never blended): each output pixel centre is mapped through the
        scaled rectified P, R, K, D to the raw image and takes the label found there; outside -> -1 (signed)
        or 0 (unsigned)."""
        self._check_image(label_img, "label")
        size = self.size if size is None else (int(size[0]), int(size[1]))
        with self._lock:
            maps = self._label_maps.get(size)
            if maps is None:
                P = self.rectified_projection("left", *size)[:3, :3]
                maps = self._build_maps(self.left, size, cv2.CV_32FC1, P=P)
                self._label_maps[size] = maps
        # Nearest lookup by index (round to the closest raw pixel centre): exact for any label dtype.
        ui = np.rint(maps[0]).astype(np.int64)
        vi = np.rint(maps[1]).astype(np.int64)
        inside = (ui >= 0) & (ui < self.width) & (vi >= 0) & (vi < self.height)
        border = 0 if label_img.dtype.kind in "ub" else -1
        out = np.full((size[1], size[0]) + label_img.shape[2:], border, dtype=label_img.dtype)
        out[inside] = label_img[vi[inside], ui[inside]]
        return out


def load_stereo_model(left_path: str | Path, right_path: str | Path) -> StereoModel:
    """StereoModel from two camera_info YAML files."""
    return StereoModel(load_camera_info(left_path), load_camera_info(right_path))


def load_rig_stereo_model() -> StereoModel:
    """StereoModel of the paper's rig from the bundled ``calib/data/firefly_{left,right}.yaml``."""
    return load_stereo_model(RIG_LEFT, RIG_RIGHT)
