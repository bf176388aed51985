"""SIMULATED calibration images: planar textures (ChArUco board, ArUco plates) seen through a known camera.

Used by the tests (and usable for dry runs of the calibration tools): every image is rendered by exact
ray casting through the camera model, so the truth is known:

1. each output pixel (sampled ``supersample`` x ``supersample`` times) is undistorted through K and the
   plumb-bob/rational D (iterated to 1e-10 px) into a normalized ray ``(x, y, 1)`` in the optical frame;
2. the ray meets the plane of each target, whose pose ``T_cam_target`` maps target-frame points
   (origin at the texture's top-left corner, x right, y down, z into the target) into the optical frame:
   ``(X, Y, 1)^T ~ [r1 r2 t]^-1 (x, y, 1)^T`` with depth ``s = 1 / (third component)``;
3. the texture is sampled bilinearly at ``(X / pixel_m - 0.5, Y / pixel_m - 0.5)`` (pixel centres), the
   nearest target wins, and the supersamples are area-averaged;
4. Gaussian blur and Gaussian noise are added (seeded).
"""
from __future__ import annotations

import math
import threading
from dataclasses import dataclass

import cv2
import numpy as np

from calib.board import BoardSpec, board_corners_m, render_board_image, render_marker_plate
from calib.camera_info import CameraInfo

_RAY_CACHE: dict[tuple, np.ndarray] = {}
_RAY_LOCK = threading.Lock()


@dataclass(frozen=True)
class PlanarTarget:
    """A flat textured target: ``texture`` (grey uint8, HxW) covering ``width_m`` x ``height_m`` in the target
    frame (origin at the texture's top-left corner, x right, y down, z into the target)."""

    texture: np.ndarray
    width_m: float
    height_m: float

    @property
    def pixel_m(self) -> float:
        return self.width_m / self.texture.shape[1]


def charuco_target(spec: BoardSpec, px_per_m: float = 4000.0) -> PlanarTarget:
    """The ChArUco board of ``spec`` as a target (board frame = target frame)."""
    tex = render_board_image(spec, px_per_m)
    return PlanarTarget(tex, tex.shape[1] / px_per_m, tex.shape[0] / px_per_m)


def marker_plate_target(marker_id: int, marker_m: float = 0.05, dictionary: str = "DICT_4X4_50",
                        px_per_marker: int = 200) -> tuple[PlanarTarget, np.ndarray]:
    """An ArUco plate (code of ``marker_m`` plus a 10 % white border) and the offset (3,) of the code's
    centre from the plate's top-left corner in the target frame (the plate centre)."""
    tex = render_marker_plate(dictionary, marker_id, px_per_marker)
    size = tex.shape[1] * marker_m / px_per_marker
    return PlanarTarget(tex, size, size), np.array([size / 2, size / 2, 0.0])


def scaled_camera_info(info: CameraInfo, width: int, height: int) -> CameraInfo:
    """``info`` at another resolution (pixel-centre convention ``c' = s (c + 0.5) - 0.5``, ``f' = s f``);
    distortion (in normalized coordinates) and R are unchanged."""
    sx, sy = width / info.width, height / info.height

    def scale(M: np.ndarray) -> np.ndarray:
        M = np.array(M, dtype=np.float64)
        S = np.diag([sx, sy, 1.0])
        M = S @ M
        M[0, 2] += 0.5 * sx - 0.5
        M[1, 2] += 0.5 * sy - 0.5
        return M

    K = scale(info.K)
    P = scale(info.P)
    return CameraInfo(info.camera_name, width, height, K, info.D, info.R, P, info.distortion_model)


def undistorted_rays(K: np.ndarray, D: np.ndarray, width: int, height: int, supersample: int = 1) -> np.ndarray:
    """(H*s, W*s, 2) normalized undistorted coordinates (x, y) of the sub-pixel sample grid; sample j of
    pixel u sits at ``u + (j + 0.5) / s - 0.5``. Cached per camera."""
    key = (np.asarray(K, np.float64).tobytes(), np.asarray(D, np.float64).tobytes(), width, height, supersample)
    with _RAY_LOCK:
        rays = _RAY_CACHE.get(key)
    if rays is not None:
        return rays
    s = supersample
    u = (np.arange(width * s) + 0.5) / s - 0.5
    v = (np.arange(height * s) + 0.5) / s - 0.5
    uu, vv = np.meshgrid(u, v)
    pts = np.stack([uu.ravel(), vv.ravel()], axis=-1).reshape(-1, 1, 2)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-10)
    und = cv2.undistortImagePoints(pts, np.asarray(K, np.float64), np.asarray(D, np.float64), criteria=crit)
    und = und.reshape(-1, 2)
    K = np.asarray(K, np.float64)
    y = (und[:, 1] - K[1, 2]) / K[1, 1]
    x = (und[:, 0] - K[0, 2] - K[0, 1] * y) / K[0, 0]
    rays = np.stack([x, y], axis=-1).reshape(height * s, width * s, 2).astype(np.float64)
    with _RAY_LOCK:
        if len(_RAY_CACHE) > 8:
            _RAY_CACHE.clear()
        _RAY_CACHE[key] = rays
    return rays


def render_targets(info: CameraInfo, targets: list[tuple[PlanarTarget, np.ndarray]], *, supersample: int = 2,
                   background: float = 70.0, black: float = 25.0, white: float = 215.0, blur_sigma_px: float = 0.6,
                   noise_sigma: float = 1.5, rng: np.random.Generator | int | None = 0) -> np.ndarray:
    """SIMULATED raw grey image (uint8, ``info.height`` x ``info.width``) of planar ``targets`` given as
    ``(target, T_cam_target)`` through ``info``'s K and D (see the module docstring). Texture 0/255 map to
    ``black``/``white`` DN; nothing hit -> ``background``."""
    rays = undistorted_rays(info.K, info.D, info.width, info.height, supersample)
    H, W = rays.shape[:2]
    x, y = rays[..., 0], rays[..., 1]
    out = np.full((H, W), float(background), np.float32)
    zbuf = np.full((H, W), np.inf)
    for target, T in targets:
        T = np.asarray(T, dtype=np.float64)
        window = _target_window(info, target, T, supersample, W, H)
        if window is None:
            continue
        r0, r1, c0, c1 = window
        xs, ys = x[r0:r1, c0:c1], y[r0:r1, c0:c1]
        Hm = np.column_stack([T[:3, 0], T[:3, 1], T[:3, 3]])
        Hinv = np.linalg.inv(Hm)
        p0 = Hinv[0, 0] * xs + Hinv[0, 1] * ys + Hinv[0, 2]
        p1 = Hinv[1, 0] * xs + Hinv[1, 1] * ys + Hinv[1, 2]
        p2 = Hinv[2, 0] * xs + Hinv[2, 1] * ys + Hinv[2, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            X, Y, depth = p0 / p2, p1 / p2, 1.0 / p2
        zb = zbuf[r0:r1, c0:c1]
        hit = (p2 > 0) & (X >= 0) & (X <= target.width_m) & (Y >= 0) & (Y <= target.height_m) & (depth < zb)
        if not hit.any():
            continue
        pix = target.pixel_m
        mu = np.where(hit, X / pix - 0.5, -10).astype(np.float32)
        mv = np.where(hit, Y / pix - 0.5, -10).astype(np.float32)
        tex = cv2.remap(target.texture.astype(np.float32), mu, mv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        val = black + (white - black) * tex / 255.0
        o = out[r0:r1, c0:c1]
        o[hit] = val[hit]
        zb[hit] = depth[hit]
    if supersample > 1:
        out = cv2.resize(out, (info.width, info.height), interpolation=cv2.INTER_AREA)
    if blur_sigma_px > 0:
        out = cv2.GaussianBlur(out, (0, 0), blur_sigma_px)
    if noise_sigma > 0:
        gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        out = out + gen.normal(0.0, noise_sigma, out.shape).astype(np.float32)
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


def _target_window(info: CameraInfo, target: PlanarTarget, T: np.ndarray, s: int, W: int, H: int
                   ) -> tuple[int, int, int, int] | None:
    """Rows/cols [r0, r1) x [c0, c1) of the supersampled image that can see ``target``: the bounding box of
    points sampled densely along its outline (curved by distortion), plus a margin; the whole image when
    part of the target is behind the camera; None when it is entirely behind."""
    t = np.linspace(0.0, 1.0, 17)
    w, h = target.width_m, target.height_m
    outline = np.concatenate([np.stack([t * w, np.zeros_like(t)], 1), np.stack([t * w, np.full_like(t, h)], 1),
                              np.stack([np.zeros_like(t), t * h], 1), np.stack([np.full_like(t, w), t * h], 1)])
    pts = np.column_stack([outline, np.zeros(len(outline))])
    uv, z = project_points(info, T, pts)
    if np.all(z <= 0):
        return None
    if np.any(z <= 0.02) or not np.all(np.isfinite(uv)):
        return 0, H, 0, W
    # a barrel-distortion model folds back far outside the image: keep the window but never trust a bbox
    # from points beyond the image by more than half its size
    if (np.any(np.abs(uv[:, 0] - info.width / 2) > info.width)
            or np.any(np.abs(uv[:, 1] - info.height / 2) > info.height)):
        return 0, H, 0, W
    margin = 4
    c0 = int(np.floor((uv[:, 0].min() + 0.5) * s)) - margin * s
    c1 = int(np.ceil((uv[:, 0].max() + 0.5) * s)) + margin * s
    r0 = int(np.floor((uv[:, 1].min() + 0.5) * s)) - margin * s
    r1 = int(np.ceil((uv[:, 1].max() + 0.5) * s)) + margin * s
    c0, c1, r0, r1 = max(c0, 0), min(c1, W), max(r0, 0), min(r1, H)
    if c0 >= c1 or r0 >= r1:
        return None
    return r0, r1, c0, c1


def project_points(info: CameraInfo, T_cam_obj: np.ndarray, points_obj: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Raw pixels (N,2) of object-frame points through ``T_cam_obj`` and K, D; and the depth (N,)."""
    T = np.asarray(T_cam_obj, np.float64)
    p = np.asarray(points_obj, np.float64).reshape(-1, 3)
    pc = p @ T[:3, :3].T + T[:3, 3]
    rvec, _ = cv2.Rodrigues(T[:3, :3])
    uv, _ = cv2.projectPoints(p, rvec, T[:3, 3].reshape(3, 1), info.K, info.D)
    return uv.reshape(-1, 2), pc[:, 2]


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The rotation (3,3) taking unit vector ``a`` onto unit vector ``b`` (shortest arc)."""
    a = np.asarray(a, float) / np.linalg.norm(a)
    b = np.asarray(b, float) / np.linalg.norm(b)
    axis = np.cross(a, b)
    s, c = np.linalg.norm(axis), float(np.dot(a, b))
    if s < 1e-12:
        return np.eye(3) if c > 0 else cv2.Rodrigues(np.array([math.pi, 0, 0]))[0]
    return cv2.Rodrigues(axis / s * math.atan2(s, c))[0]


def look_at(eye: np.ndarray, target: np.ndarray, down_hint: np.ndarray) -> np.ndarray:
    """T_world_cam (4,4) of an optical camera at ``eye`` looking at ``target`` with its image y axis (down)
    as close as possible to ``down_hint`` (all in the world frame)."""
    z = np.asarray(target, float) - np.asarray(eye, float)
    z /= np.linalg.norm(z)
    x = np.cross(np.asarray(down_hint, float), z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, y, z])
    T[:3, 3] = eye
    return T


def random_board_poses(spec: BoardSpec, cams: list[CameraInfo], n: int, rng: np.random.Generator | int = 0, *,
                       distance_m: tuple[float, float] = (0.35, 0.7), max_tilt_deg: float = 40.0,
                       max_roll_deg: float = 30.0, min_visible: float = 0.6,
                       T_first_cam: list[np.ndarray] | None = None, max_tries: int = 2000) -> list[np.ndarray]:
    """``n`` poses T_cam0_board (of the first camera) from which at least ``min_visible`` of the board's
    corners project inside every camera of ``cams`` (camera i at ``T_first_cam[i]``, mapping camera-i points
    to the first camera's frame; identity for the first). Poses vary distance, tilt (view direction off the
    board normal), roll and where the board lands in the image, so views cover the image and constrain
    the distortion."""
    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    T_first_cam = T_first_cam or [np.eye(4)] * len(cams)
    corners = board_corners_m(spec)
    w, h = spec.size_m
    centre = np.array([w / 2, h / 2, 0.0])
    cam0 = cams[0]
    poses: list[np.ndarray] = []
    for _ in range(max_tries):
        if len(poses) == n:
            break
        d = gen.uniform(*distance_m)
        tilt = math.radians(gen.uniform(0, max_tilt_deg))
        az = gen.uniform(0, 2 * math.pi)
        # camera on the -z side of the board (z points into the board)
        direction = np.array([math.sin(tilt) * math.cos(az), math.sin(tilt) * math.sin(az), -math.cos(tilt)])
        T_board_cam = look_at(centre + d * direction, centre, np.array([0.0, 1.0, 0.0]))
        roll = math.radians(gen.uniform(-max_roll_deg, max_roll_deg))
        # put the board centre at a random image position: rotate the camera about its own centre
        u0 = gen.uniform(0.2, 0.8) * cam0.width
        v0 = gen.uniform(0.2, 0.8) * cam0.height
        ray = np.array([(u0 - cam0.K[0, 2]) / cam0.K[0, 0], (v0 - cam0.K[1, 2]) / cam0.K[1, 1], 1.0])
        Rc = rotation_between(ray, np.array([0.0, 0.0, 1.0]))
        Rroll = cv2.Rodrigues(np.array([0.0, 0.0, roll]))[0]
        T_board_cam[:3, :3] = T_board_cam[:3, :3] @ Rroll @ Rc
        T_cam_board = np.linalg.inv(T_board_cam)
        ok = True
        for info, T_fc in zip(cams, T_first_cam):
            uv, z = project_points(info, np.linalg.inv(T_fc) @ T_cam_board, corners)
            inside = ((z > 0) & (uv[:, 0] > 8) & (uv[:, 0] < info.width - 9)
                      & (uv[:, 1] > 8) & (uv[:, 1] < info.height - 9))
            if inside.mean() < min_visible:
                ok = False
                break
        if ok:
            poses.append(T_cam_board)
    if len(poses) < n:
        raise RuntimeError(f"random_board_poses: found only {len(poses)} of {n} poses with the board in view")
    return poses


def synthetic_stereo_views(left: CameraInfo, right: CameraInfo, T_left_right: np.ndarray, spec: BoardSpec,
                           n: int, rng: int = 0, **pose_kw) -> tuple[list[tuple[str, np.ndarray, np.ndarray]],
                                                                     list[np.ndarray]]:
    """SIMULATED stereo calibration set: ``n`` pairs (name, left, right grey images) of the ChArUco board of
    ``spec`` at random poses visible to both cameras (``T_left_right`` maps right-optical points into the
    left optical frame), and the true poses T_left_board."""
    gen = np.random.default_rng(rng)
    poses = random_board_poses(spec, [left, right], n, gen, T_first_cam=[np.eye(4), T_left_right], **pose_kw)
    target = charuco_target(spec)
    T_right_left = np.linalg.inv(T_left_right)
    pairs = []
    for i, T in enumerate(poses):
        l_img = render_targets(left, [(target, T)], rng=gen)
        r_img = render_targets(right, [(target, T_right_left @ T)], rng=gen)
        pairs.append((f"view_{i:03d}", l_img, r_img))
    return pairs, poses


def board_facing_camera(T_map_cam: np.ndarray, spec: BoardSpec, distance_m: float) -> np.ndarray:
    """T_map_board of the ``spec`` board centred on the optical axis of a camera at ``T_map_cam``,
    ``distance_m`` ahead, facing it (board z along the optical axis, board x/y along the camera's)."""
    T = np.eye(4)
    T[:3, :3] = np.asarray(T_map_cam, float)[:3, :3]
    w, h = spec.size_m
    centre = T_map_cam[:3, 3] + distance_m * T_map_cam[:3, 2]
    T[:3, 3] = centre - T[:3, :3] @ np.array([w / 2, h / 2, 0.0])
    return T


def random_arm_views(robot_model, q_center: np.ndarray, T_map_board: np.ndarray, spec: BoardSpec, cam: CameraInfo,
                     n: int, rng: np.random.Generator | int = 0, spread_rad: float = 0.25, min_visible: float = 0.7,
                     max_tries: int = 2000) -> list[np.ndarray]:
    """``n`` joint configurations around ``q_center`` (uniform +-``spread_rad`` per joint) from which the left
    camera (``robot_model.fk_camera``) sees at least ``min_visible`` of the board's corners."""
    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    corners = board_corners_m(spec)
    out: list[np.ndarray] = []
    for _ in range(max_tries):
        if len(out) == n:
            break
        q = np.asarray(q_center, float) + gen.uniform(-spread_rad, spread_rad, 6)
        T_cam_board = np.linalg.inv(robot_model.fk_camera(q)) @ T_map_board
        uv, z = project_points(cam, T_cam_board, corners)
        inside = (z > 0.15) & (uv[:, 0] > 8) & (uv[:, 0] < cam.width - 9) & (uv[:, 1] > 8) & (uv[:, 1] < cam.height - 9)
        if inside.mean() >= min_visible:
            out.append(q)
    if len(out) < n:
        raise RuntimeError(f"random_arm_views: found only {len(out)} of {n} configurations seeing the board")
    return out


def marker_scene_targets(markers: dict[int, np.ndarray], marker_m: float = 0.05, dictionary: str = "DICT_4X4_50"
                         ) -> list[tuple[PlanarTarget, np.ndarray]]:
    """SIMULATED marker plates: ``markers`` maps id -> T_map_marker (4,4), the code's centre and orientation
    (z into the plate); returns (target, T_map_target) with the target frame at the plate's corner."""
    out = []
    for mid, T in markers.items():
        target, centre = marker_plate_target(mid, marker_m, dictionary)
        T_centre_corner = np.eye(4)
        T_centre_corner[:3, 3] = -centre
        out.append((target, np.asarray(T, float) @ T_centre_corner))
    return out


def render_stereo_scene(left: CameraInfo, right: CameraInfo, T_left_right: np.ndarray, T_map_cam: np.ndarray,
                        scene: list[tuple[PlanarTarget, np.ndarray]], rng: np.random.Generator | int = 0
                        ) -> tuple[np.ndarray, np.ndarray]:
    """SIMULATED raw (left, right) grey images of planar targets given in the map frame, the left camera at
    ``T_map_cam`` (raw left optical frame) and the right one at ``T_map_cam @ T_left_right``."""
    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    T_cam_map = np.linalg.inv(T_map_cam)
    T_right_map = np.linalg.inv(T_left_right) @ T_cam_map
    l_img = render_targets(left, [(t, T_cam_map @ T) for t, T in scene], rng=gen)
    r_img = render_targets(right, [(t, T_right_map @ T) for t, T in scene], rng=gen)
    return l_img, r_img
