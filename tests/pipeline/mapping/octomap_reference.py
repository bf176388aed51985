"""Test helper: the same cloud through OctoMap itself (octomap-python), read back onto a grid's voxels."""
from __future__ import annotations

import numpy as np
import octomap

from pipeline.mapping import MapConfig, SemanticOccupancyGrid


def octree_for(cfg: MapConfig) -> octomap.OcTree:
    t = octomap.OcTree(cfg.resolution_m)
    t.setProbHit(cfg.prob_hit)
    t.setProbMiss(cfg.prob_miss)
    t.setClampingThresMin(cfg.clamp_min)
    t.setClampingThresMax(cfg.clamp_max)
    t.setOccupancyThres(cfg.occupancy_threshold)
    return t


def insert(t: octomap.OcTree, points: np.ndarray, origin, max_range_m: float) -> None:
    """OctoMap's own insertPointCloud(discretize=True, lazy_eval=True), unbounded (no BBX)."""
    t.insertPointCloud(np.ascontiguousarray(points, dtype=np.float64), np.asarray(origin, dtype=np.float64),
                       max_range_m, True, True)
    t.updateInnerOccupancy()


def leaves_on_grid(t: octomap.OcTree, grid: SemanticOccupancyGrid) -> tuple[np.ndarray, np.ndarray]:
    """(observed (nx,ny,nz) bool, log_odds float32) of OctoMap's leaves that fall on the grid's voxels."""
    observed = np.zeros(grid.shape, dtype=bool)
    lo = np.zeros(grid.shape, dtype=np.float32)
    res = grid.resolution_m
    first = grid.index_to_center([[0, 0, 0]])[0]
    last = grid.index_to_center([np.array(grid.shape) - 1])[0]
    coords, sizes, values = [], [], []
    for leaf in t.begin_leafs_bbx(first, last):
        coords.append(leaf.getCoordinate())
        sizes.append(leaf.getSize())
        values.append(leaf.getValue())
    coords = np.asarray(coords, dtype=np.float64).reshape(-1, 3)
    sizes = np.asarray(sizes, dtype=np.float64)
    values = np.asarray(values, dtype=np.float32)
    for n in np.unique(np.round(sizes / res).astype(int)):
        sel = np.round(sizes / res).astype(int) == n
        base = np.floor((coords[sel] - n * res / 2 + res / 2) / res).astype(np.int64) - grid.key_min
        off = np.stack(np.meshgrid(*[np.arange(n)] * 3, indexing="ij"), -1).reshape(-1, 3)
        ijk = (base[:, None, :] + off[None]).reshape(-1, 3)
        val = np.repeat(values[sel], len(off))
        ok = np.all((ijk >= 0) & (ijk < np.array(grid.shape)), axis=1)
        observed[tuple(ijk[ok].T)] = True
        lo[tuple(ijk[ok].T)] = val[ok]
    return observed, lo
