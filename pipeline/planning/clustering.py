"""Seeded k-means (k-means++ initialisation) of target voxels and the workspace-sphere pre-filter.

The paper's code (UPSTREAM.md §2.4 items 2-3) keeps a target voxel f if its signed distance to the
workspace bounding sphere, |f - c| - r, is below ideal_distance / 2 = 0.2 m, then clusters the kept voxels
with K = max(1, floor(N / 100)) centres: k-means++ initialisation from a fixed seed, at most 50 Lloyd
iterations, stopping when no centre moves more than 1e-4 m; an empty cluster keeps its previous centre.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


def sphere_prefilter(points: np.ndarray, sphere_center: np.ndarray | None, sphere_radius_m: float | None,
                     margin_m: float) -> np.ndarray:
    """Boolean mask (N,) of points (N,3) with |p - c| - r < margin_m; all True without a sphere."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if sphere_center is None or sphere_radius_m is None:
        return np.ones(len(points), dtype=bool)
    d = np.linalg.norm(points - np.asarray(sphere_center, dtype=np.float64), axis=1) - float(sphere_radius_m)
    return d < margin_m


def cluster_count(n_points: int, points_per_cluster: int) -> int:
    """K = max(1, floor(N / points_per_cluster)) (0 for no points)."""
    if n_points <= 0:
        return 0
    return max(1, n_points // points_per_cluster)


def kmeans_plus_plus(points: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
    """k initial centres (k,3) by k-means++: the first uniformly, each next one with probability
    proportional to the squared distance to the nearest chosen centre."""
    n = len(points)
    centres = np.empty((k, points.shape[1]))
    centres[0] = points[rng.integers(n)]
    d2 = np.sum((points - centres[0]) ** 2, axis=1)
    for j in range(1, k):
        total = float(d2.sum())
        if total <= 0.0:          # all points coincide with chosen centres: duplicate
            centres[j:] = centres[0]
            break
        idx = int(np.searchsorted(np.cumsum(d2), rng.random() * total, side="right"))
        centres[j] = points[min(idx, n - 1)]
        d2 = np.minimum(d2, np.sum((points - centres[j]) ** 2, axis=1))
    return centres


def kmeans(points: np.ndarray, k: int, seed: int, max_iterations: int = 50,
           tolerance_m: float = 1e-4) -> tuple[np.ndarray, np.ndarray]:
    """Lloyd's k-means of points (N,3) into k clusters; returns (centres (k,3), labels (N,)).

    Initialised by k-means++ from np.random.default_rng(seed); stops after max_iterations or when the
    largest centre shift is below tolerance_m; an empty cluster keeps its previous centre.
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    n = len(points)
    if n == 0 or k <= 0:
        return np.zeros((0, 3)), np.zeros(0, dtype=np.int64)
    k = min(k, n)
    rng = np.random.default_rng(seed)
    centres = kmeans_plus_plus(points, k, rng)
    for _ in range(max_iterations):
        labels = _nearest(points, centres)
        counts = np.bincount(labels, minlength=k).astype(np.float64)
        sums = np.stack([np.bincount(labels, weights=points[:, a], minlength=k) for a in range(3)], axis=1)
        new = centres.copy()
        nonempty = counts > 0
        new[nonempty] = sums[nonempty] / counts[nonempty, None]
        shift = float(np.max(np.linalg.norm(new - centres, axis=1)))
        centres = new
        if shift < tolerance_m:
            break
    return centres, _nearest(points, centres)


def _nearest(points: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """Index (N,) of the nearest centre of each point: a dense distance matrix when small, else a k-d tree."""
    if len(points) * len(centres) <= 2_000_000:
        d2 = (np.sum(centres ** 2, axis=1)[None, :] - 2.0 * points @ centres.T)  # |p|^2 is the same per row
        return np.argmin(d2, axis=1).astype(np.int64)
    return cKDTree(centres).query(points)[1].astype(np.int64)


def cluster_targets(points: np.ndarray, points_per_cluster: int, seed: int, max_iterations: int = 50,
                    tolerance_m: float = 1e-4) -> np.ndarray:
    """Centroids (K,3) of the target voxels (N,3), K = max(1, floor(N / points_per_cluster))."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    k = cluster_count(len(points), points_per_cluster)
    centres, _ = kmeans(points, k, seed, max_iterations, tolerance_m)
    return centres
