"""Candidate viewpoint generation: midplane grid, spherical-cap orientations, hemisphere views.

Follows the paper's code (UPSTREAM.md §2.2, §2.4 items 4-5):

* Midplane grid (`computePlane` + `generateViewpointsFromPlane`): mid = ROI centre, d_vec = p_start - mid.
  If |d_x| >= |d_y| the plane is the YZ plane at x = mid.x, else the XZ plane at y = mid.y. With d the
  component of d_vec along the plane normal, the footprint is w = 2 d tan(HFOV/2), h = 2 d tan(VFOV/2), the
  spacing du = w (1 - rho), dv = h (1 - rho) (rho = overlap 0.42), the counts n_u = max(1, ceil(W / du)),
  n_v = max(1, ceil(H / dv)) over the ROI extents W (in-plane horizontal) and H (z), centred on mid. The
  camera positions lie on the parallel plane through the start camera; every pose keeps the start camera's
  orientation. The paper uses the signed d (a camera on the far side breaks it); here |d| is used.
* Lawnmower order (`lawnmowerSortViewpoints`): rows by z descending, within a row by the horizontal axis
  descending, every second row reversed. Rows are grouped with a tolerance (the paper needs exact z equality).
* Spherical caps (`generateSphericalCaps(max_theta = 60 deg, angular_res = 30 deg)`): per grid pose,
  tilts theta = 0, 30, 60 deg from the start optical axis; ring i has m = ceil(2 pi sin(theta) / res)
  azimuths phi_k = 2 pi k / m, offset by pi / m on odd rings; 1 + 6 + 11 = 18 orientations.
  q = R_min(z0 -> dir(theta, phi)) q0, dir expressed in the start camera's axes.
* Hemisphere views around a centroid c (`sampleViewsFromHemisphere`): r = cbrt(r_min^3 + U (r_max^3 - r_min^3)),
  theta = min(|N(0, sigma)|, pi/2), phi ~ U(0, 2 pi); position = c + r (sin theta cos phi x0 +
  sin theta sin phi y0 - cos theta z0) in the start camera's axes (views on the robot side of c);
  rejection keeps views >= min_spacing apart (at most max_attempts draws); look-at c with inherited roll.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pipeline.planning.geometry import look_at_inherit_roll, make_pose, rotation_between
from pipeline.planning.rays import PlanningCameraOptions

#: Candidate sources (CandidateSet.source values).
SOURCE_GRID = 0          # a midplane grid pose (tilt 0)
SOURCE_CAP = 1           # a tilted spherical-cap orientation at a grid position
SOURCE_FRONTIER = 2      # a hemisphere view of a frontier cluster
SOURCE_LOW_CONFIDENCE = 3  # a hemisphere view of a low-confidence cluster
SOURCE_NAMES = {SOURCE_GRID: "grid", SOURCE_CAP: "cap", SOURCE_FRONTIER: "frontier",
                SOURCE_LOW_CONFIDENCE: "low_confidence"}


@dataclass(frozen=True)
class CandidateOptions:
    """Candidate generation parameters (the paper's experiment values by default).

    Fields:
        overlap: overlap ratio rho of adjacent grid footprints, in [0, 1) (paper 0.42).
        row_tolerance_m: grid poses whose z differs by less than this share a lawnmower row.
        cap_max_theta_deg: largest spherical-cap tilt from the start optical axis, degrees (paper 60).
        cap_angular_res_deg: tilt step and azimuth arc spacing of the caps, degrees (paper 30).
        views_per_cluster: hemisphere views per cluster centroid (paper 7).
        view_radius_min_m: smallest camera-to-centroid distance (paper 0.3 = ideal 0.4 - 0.1).
        view_radius_max_m: largest camera-to-centroid distance (paper 0.5).
        view_theta_sigma_rad: sigma of the half-normal polar angle off the start axis (paper 0.5).
        view_min_spacing_m: minimum distance between two views of one cluster (paper 0.05).
        view_max_attempts: rejection-sampling draws per cluster (paper 1000).
        voxels_per_cluster: k-means K = max(1, floor(N / voxels_per_cluster)) (paper 100).
        kmeans_max_iterations: k-means iteration limit (paper 50).
        kmeans_tolerance_m: stop when no centre moves more than this (paper 1e-4).
        sphere_margin_m: keep target voxels whose signed distance to the workspace bounding sphere is
            below this (paper ideal_camera_distance / 2 = 0.2).
        seed: seed of k-means++ and of the hemisphere sampler (paper 42 for k-means).
    """

    overlap: float = 0.42
    row_tolerance_m: float = 1e-4
    cap_max_theta_deg: float = 60.0
    cap_angular_res_deg: float = 30.0
    views_per_cluster: int = 7
    view_radius_min_m: float = 0.3
    view_radius_max_m: float = 0.5
    view_theta_sigma_rad: float = 0.5
    view_min_spacing_m: float = 0.05
    view_max_attempts: int = 1000
    voxels_per_cluster: int = 100
    kmeans_max_iterations: int = 50
    kmeans_tolerance_m: float = 1e-4
    sphere_margin_m: float = 0.2
    seed: int = 42

    def __post_init__(self) -> None:
        if not 0.0 <= self.overlap < 1.0:
            raise ValueError(f"overlap: must be in [0, 1), got {self.overlap}")
        if not self.row_tolerance_m > 0.0:
            raise ValueError(f"row_tolerance_m: must be > 0, got {self.row_tolerance_m}")
        if not 0.0 <= self.cap_max_theta_deg < 180.0:
            raise ValueError(f"cap_max_theta_deg: must be in [0, 180), got {self.cap_max_theta_deg}")
        if not self.cap_angular_res_deg > 0.0:
            raise ValueError(f"cap_angular_res_deg: must be > 0, got {self.cap_angular_res_deg}")
        for name in ("views_per_cluster", "view_max_attempts", "voxels_per_cluster", "kmeans_max_iterations"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < (0 if name == "views_per_cluster" else 1):
                raise ValueError(f"{name}: must be an integer >= {0 if name == 'views_per_cluster' else 1}, got {v!r}")
        if not 0.0 < self.view_radius_min_m <= self.view_radius_max_m:
            raise ValueError(f"view_radius_min_m: must be in (0, view_radius_max_m={self.view_radius_max_m}], "
                             f"got {self.view_radius_min_m}")
        if not self.view_theta_sigma_rad >= 0.0:
            raise ValueError(f"view_theta_sigma_rad: must be >= 0, got {self.view_theta_sigma_rad}")
        if not self.view_min_spacing_m >= 0.0:
            raise ValueError(f"view_min_spacing_m: must be >= 0, got {self.view_min_spacing_m}")
        if not self.kmeans_tolerance_m > 0.0:
            raise ValueError(f"kmeans_tolerance_m: must be > 0, got {self.kmeans_tolerance_m}")


@dataclass
class CandidateSet:
    """N candidate camera poses with where each came from.

    Fields:
        T_map_cam: (N, 4, 4) poses of the left optical frame in the map frame.
        source: (N,) int, one of SOURCE_* (grid, cap, frontier, low_confidence).
        group: (N,) int, the grid position index (grid/cap) or the cluster index (hemisphere views).
    """

    T_map_cam: np.ndarray
    source: np.ndarray
    group: np.ndarray

    def __len__(self) -> int:
        return int(self.T_map_cam.shape[0])

    @property
    def positions(self) -> np.ndarray:
        return self.T_map_cam[:, :3, 3]

    @staticmethod
    def empty() -> "CandidateSet":
        return CandidateSet(np.zeros((0, 4, 4)), np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64))

    @staticmethod
    def concatenate(sets: list["CandidateSet"]) -> "CandidateSet":
        sets = [s for s in sets if len(s)]
        if not sets:
            return CandidateSet.empty()
        return CandidateSet(np.concatenate([s.T_map_cam for s in sets]),
                            np.concatenate([s.source for s in sets]),
                            np.concatenate([s.group for s in sets]))

    def subset(self, index: np.ndarray) -> "CandidateSet":
        return CandidateSet(self.T_map_cam[index], self.source[index], self.group[index])

    def counts_by_source(self) -> dict[str, int]:
        return {name: int(np.count_nonzero(self.source == s)) for s, name in SOURCE_NAMES.items()}


@dataclass(frozen=True)
class MidplaneGrid:
    """The planar midplane grid: positions (N,3) in lawnmower order and how it was laid out.

    Fields:
        positions: (N, 3) camera positions, metres, map frame, lawnmower (boustrophedon) order.
        normal_axis: 0 (YZ plane, normal x) or 1 (XZ plane, normal y).
        distance_m: start-camera-to-midplane distance |d| used for the footprint.
        footprint_m: (w, h) footprint on the midplane.
        spacing_m: (du, dv) grid spacing.
        shape: (n_u, n_v) counts along the in-plane horizontal axis and z.
    """

    positions: np.ndarray
    normal_axis: int
    distance_m: float
    footprint_m: tuple[float, float]
    spacing_m: tuple[float, float]
    shape: tuple[int, int]


def midplane_grid(roi_min: np.ndarray, roi_max: np.ndarray, start_position: np.ndarray,
                  camera: PlanningCameraOptions, options: CandidateOptions) -> MidplaneGrid:
    """The paper's midplane grid of camera positions for the ROI box [roi_min, roi_max] (map frame, m),
    seen from the start camera position (3,), in lawnmower order (see the module docstring)."""
    roi_min = np.asarray(roi_min, dtype=np.float64)
    roi_max = np.asarray(roi_max, dtype=np.float64)
    p0 = np.asarray(start_position, dtype=np.float64)
    if roi_min.shape != (3,) or roi_max.shape != (3,) or np.any(roi_max <= roi_min):
        raise ValueError(f"roi: must be two 3-vectors with roi_max > roi_min, got {roi_min} / {roi_max}")
    mid = 0.5 * (roi_min + roi_max)
    d_vec = p0 - mid
    normal_axis = 0 if abs(d_vec[0]) >= abs(d_vec[1]) else 1
    h_axis = 1 - normal_axis
    d = abs(float(d_vec[normal_axis]))
    w = 2.0 * d * math.tan(math.radians(camera.hfov_deg) / 2.0)
    h = 2.0 * d * math.tan(math.radians(camera.vfov_deg) / 2.0)
    du, dv = w * (1.0 - options.overlap), h * (1.0 - options.overlap)
    W = float(roi_max[h_axis] - roi_min[h_axis])
    H = float(roi_max[2] - roi_min[2])
    n_u = max(1, math.ceil(W / du)) if du > 0 else 1
    n_v = max(1, math.ceil(H / dv)) if dv > 0 else 1
    us = mid[h_axis] + (np.arange(n_u) - (n_u - 1) / 2.0) * du
    vs = mid[2] + (np.arange(n_v) - (n_v - 1) / 2.0) * dv
    pos = np.zeros((n_u * n_v, 3))
    uu, vv = np.meshgrid(us, vs, indexing="ij")
    pos[:, normal_axis] = p0[normal_axis]
    pos[:, h_axis] = uu.ravel()
    pos[:, 2] = vv.ravel()
    order = lawnmower_order(pos, h_axis, options.row_tolerance_m)
    return MidplaneGrid(pos[order], normal_axis, d, (w, h), (du, dv), (n_u, n_v))


def lawnmower_order(positions: np.ndarray, horizontal_axis: int, row_tolerance_m: float = 1e-4) -> np.ndarray:
    """Index order (N,) visiting positions (N,3) row by row: rows by z descending, within a row by the
    horizontal axis descending, every second row reversed (boustrophedon). z values closer than
    row_tolerance_m share a row."""
    positions = np.asarray(positions, dtype=np.float64)
    if len(positions) == 0:
        return np.zeros(0, dtype=np.int64)
    by_z = np.argsort(-positions[:, 2], kind="stable")
    rows: list[list[int]] = []
    row_z = None
    for i in by_z:
        z = positions[i, 2]
        if row_z is None or abs(z - row_z) >= row_tolerance_m:
            rows.append([])
            row_z = z
        rows[-1].append(int(i))
    order: list[int] = []
    for r, row in enumerate(rows):
        row_sorted = sorted(row, key=lambda k: -positions[k, horizontal_axis])
        order.extend(row_sorted[::-1] if r % 2 == 1 else row_sorted)
    return np.asarray(order, dtype=np.int64)


def cap_directions(max_theta_deg: float, angular_res_deg: float) -> np.ndarray:
    """Unit directions (M, 3) of the spherical cap in the reference camera frame (z = optical axis).

    Tilts theta_i = i * res for i = 0 .. floor(max/res) (0, 30, 60 deg by default); ring i > 0 has
    m_i = ceil(2 pi sin(theta_i) / res) azimuths phi_k = 2 pi k / m_i + (pi / m_i if i is odd), so the
    paper's 60/30 deg cap has 1 + 6 + 11 = 18 directions; dir = (sin t cos p, sin t sin p, cos t).
    """
    res = math.radians(angular_res_deg)
    n_rings = int(math.floor(max_theta_deg / angular_res_deg + 1e-9))
    dirs = [np.array([0.0, 0.0, 1.0])]
    for i in range(1, n_rings + 1):
        theta = i * res
        m = int(math.ceil(2.0 * math.pi * math.sin(theta) / res - 1e-9))
        if m < 1:
            continue
        offset = math.pi / m if i % 2 == 1 else 0.0
        for k in range(m):
            phi = 2.0 * math.pi * k / m + offset
            dirs.append(np.array([math.sin(theta) * math.cos(phi), math.sin(theta) * math.sin(phi),
                                  math.cos(theta)]))
    return np.array(dirs)


def cap_rotations(R_ref: np.ndarray, options: CandidateOptions) -> np.ndarray:
    """Rotations (M,3,3) of the cap: R_min(z_ref -> R_ref dir_m) R_ref, dir_m from cap_directions."""
    R_ref = np.asarray(R_ref, dtype=np.float64)
    dirs_map = cap_directions(options.cap_max_theta_deg, options.cap_angular_res_deg) @ R_ref.T
    z_ref = np.broadcast_to(R_ref[:, 2], dirs_map.shape)
    return rotation_between(z_ref, dirs_map) @ R_ref


def grid_with_caps(grid_positions: np.ndarray, R_ref: np.ndarray, options: CandidateOptions) -> CandidateSet:
    """Every grid position (G,3) with every cap orientation: G * M candidates (990 for 55 x 18),
    position-major (the M orientations of grid pose 0 first); the tilt-0 one is SOURCE_GRID."""
    rots = cap_rotations(R_ref, options)
    G, M = len(grid_positions), len(rots)
    R = np.broadcast_to(rots[None], (G, M, 3, 3)).reshape(-1, 3, 3)
    t = np.repeat(np.asarray(grid_positions, dtype=np.float64), M, axis=0)
    source = np.tile(np.where(np.arange(M) == 0, SOURCE_GRID, SOURCE_CAP), G)
    group = np.repeat(np.arange(G), M)
    return CandidateSet(make_pose(R, t), source.astype(np.int64), group.astype(np.int64))


def hemisphere_views(centroids: np.ndarray, R_ref: np.ndarray, options: CandidateOptions,
                     rng: np.random.Generator, source: int) -> CandidateSet:
    """Up to views_per_cluster hemisphere views around each centroid (K,3), looking at it (see the module
    docstring); `source` tags them (SOURCE_FRONTIER or SOURCE_LOW_CONFIDENCE), `group` is the centroid index."""
    centroids = np.asarray(centroids, dtype=np.float64).reshape(-1, 3)
    n_views = options.views_per_cluster
    if len(centroids) == 0 or n_views == 0:
        return CandidateSet.empty()
    R_ref = np.asarray(R_ref, dtype=np.float64)
    x0, y0, z0 = R_ref[:, 0], R_ref[:, 1], R_ref[:, 2]
    r3_min, r3_max = options.view_radius_min_m ** 3, options.view_radius_max_m ** 3
    min_sq = options.view_min_spacing_m ** 2
    batch = min(options.view_max_attempts, max(4 * n_views, 16))
    all_pos, all_tgt, all_grp = [], [], []
    for k, c in enumerate(centroids):
        accepted: list[np.ndarray] = []
        attempts = 0
        while len(accepted) < n_views and attempts < options.view_max_attempts:
            nb = min(batch, options.view_max_attempts - attempts)
            attempts += nb
            r = np.cbrt(r3_min + rng.random(nb) * (r3_max - r3_min))
            theta = np.minimum(np.abs(rng.normal(0.0, options.view_theta_sigma_rad, nb)), math.pi / 2.0)
            phi = rng.random(nb) * 2.0 * math.pi
            offs = (np.sin(theta) * np.cos(phi))[:, None] * x0 + (np.sin(theta) * np.sin(phi))[:, None] * y0 \
                - np.cos(theta)[:, None] * z0
            for p in c + r[:, None] * offs:
                if not accepted or float(np.min(np.sum((np.asarray(accepted) - p) ** 2, axis=1))) >= min_sq:
                    accepted.append(p)
                    if len(accepted) == n_views:
                        break
        all_pos.extend(accepted)
        all_tgt.extend([c] * len(accepted))
        all_grp.extend([k] * len(accepted))
    if not all_pos:
        return CandidateSet.empty()
    pos = np.array(all_pos)
    R = look_at_inherit_roll(pos, np.array(all_tgt), R_ref)
    n = len(pos)
    return CandidateSet(make_pose(R, pos), np.full(n, source, dtype=np.int64), np.array(all_grp, dtype=np.int64))
