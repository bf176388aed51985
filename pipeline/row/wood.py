"""Which tree a point of the row is on, from the trees' wood in the map: the row's wood is every tree's occupied
voxels moved into the row frame (less those another tree's map observed free, below), and each voxel of it belongs to the tree whose leader it
reaches first along the wood (the shortest path through 26-connected occupied voxels to the voxels within
`leader_radius_m` of a trunk's vertical axis; multi-source Dijkstra, path length in metres).

A symptom is assigned to the tree of the nearest wood voxel within `attach_m` of it that some leader reaches
(its branch's tree), not to the nearest trunk: a neighbour's branch reaching past the midpoint between two
trunks keeps its tree. A symptom with no such voxel (its branch never seen, or cut off from every leader in
the map) falls back to the nearest trunk in the ground plane (pipeline/row/rowmap.py nearest_tree), and says so.

Which voxels are wood: a cell of the row grid is wood when some tree map calls it occupied and no tree map
that observed it calls it free (`free_veto`, on by default). Every stop's map sees the neighbours' canopies
from another side; the 4 cm stereo maps put noise voxels into the gaps between a branch tip and the
neighbour's leader, and a gap one map filled is often one another map's rays crossed. The union of the maps
(`free_veto=False`, the first row map) keeps every such bridge. Measured on the kept 30-view rows
(docs/experiments.md): wrong-tree symptoms 6 + 4 -> 3 + 3 on row seed 0's two visits (tuned there, with
`leader_radius_m` 0.04), 4 -> 3 on row seed 1 (checked); the nearest trunk gives 5 + 4 and 5.

Frames and units: row frame (pipeline/row/frame.py), metres. Each tree's map (trees/<id>/map.npz) is in the
base-footprint frame of its stop; `RowWood.add_map` takes it with the stop's pose row<-footprint. Voxels lower
than `min_height_m` (the ground, weeds) are left out so no path walks along the floor from one tree to the next.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.row.frame import Pose2


@dataclass(frozen=True)
class WoodAssignment:
    """The tree a point is on: tree id, how it was decided ("wood": along the branch; "nearest trunk": the
    fallback) and, for "wood", the path length from the voxel to that tree's leader (m)."""

    tree_id: str
    by: str
    path_m: float | None = None


class RowWood:
    """The row's wood: occupied voxel cells (row frame, cell size `resolution_m`) of every tree's map."""

    def __init__(self, resolution_m: float = 0.04, min_height_m: float = 0.1, leader_radius_m: float = 0.04,
                 attach_m: float = 0.08, free_veto: bool = True):
        if not resolution_m > 0:
            raise ValueError(f"resolution_m: must be > 0, got {resolution_m!r}")
        self.resolution_m, self.min_height_m = float(resolution_m), float(min_height_m)
        self.leader_radius_m, self.attach_m = float(leader_radius_m), float(attach_m)
        self.free_veto = bool(free_veto)
        self._occ: list[np.ndarray] = []    # (n, 3) int64 cells some map called occupied
        self._free: list[np.ndarray] = []   # (n, 3) int64 cells some map observed free
        self._cells_cache: np.ndarray | None = None
        self._labels: dict | None = None   # the last labelling: {"key": trunks, "value": _label(...)}

    def _to_cells(self, points_row: np.ndarray) -> np.ndarray:
        p = np.asarray(points_row, dtype=np.float64).reshape(-1, 3)
        p = p[p[:, 2] >= self.min_height_m]
        return np.unique(np.floor(p / self.resolution_m).astype(np.int64), axis=0).reshape(-1, 3)

    def add_points(self, points_row: np.ndarray) -> None:
        """Occupied points (n, 3), row frame, m (each marks the cell it falls in)."""
        self._occ.append(self._to_cells(points_row))
        self._cells_cache = self._labels = None

    def add_free_points(self, points_row: np.ndarray) -> None:
        """Points (n, 3; row frame, m) a map observed free: with `free_veto` their cells are not wood."""
        self._free.append(self._to_cells(points_row))
        self._cells_cache = self._labels = None

    def add_map(self, grid, base_row: Pose2) -> None:
        """A tree's map (SemanticOccupancyGrid, footprint frame of its stop) whose stop is `base_row`
        (row<-footprint): its occupied voxel centres (symptoms included: they sit on the wood) and, with
        `free_veto`, the centres of the voxels it observed free."""
        self.add_points(base_row.apply(grid.occupied_voxel_centers()))
        if self.free_veto:
            self.add_free_points(base_row.apply(grid.index_to_center(np.argwhere(grid.free_mask()))))

    def cells(self) -> np.ndarray:
        """The wood's cells (n, 3) int64 (index = floor(row-frame position / resolution_m)), sorted."""
        if self._cells_cache is None:
            occ = np.unique(np.vstack(self._occ), axis=0) if self._occ else np.zeros((0, 3), np.int64)
            free = np.unique(np.vstack(self._free), axis=0) if self._free else np.zeros((0, 3), np.int64)
            if self.free_veto and len(free) and len(occ):
                lo = np.minimum(occ.min(0), free.min(0))
                shape = tuple(int(v) for v in np.maximum(occ.max(0), free.max(0)) - lo + 1)
                occ = occ[~np.isin(np.ravel_multi_index((occ - lo).T, shape),
                                   np.ravel_multi_index((free - lo).T, shape))]
            self._cells_cache = occ
        return self._cells_cache

    def __len__(self) -> int:
        return len(self.cells())

    def _label(self, trunks: dict[str, tuple[float, float]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(cell centres (n, 3), index of the owning tree in `trunks` (-1: reached by none), path length m)."""
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import dijkstra

        ids = list(trunks)
        idx = self.cells()
        n = len(idx)
        centers = (idx + 0.5) * self.resolution_m
        if n == 0:
            return centers, np.zeros(0, dtype=np.int64), np.zeros(0)
        lo = idx.min(0)
        shape = idx.max(0) - lo + 3
        lin = np.ravel_multi_index((idx - lo + 1).T, tuple(shape))
        order = np.argsort(lin)
        lin_sorted = lin[order]
        rows, cols, w = [], [], []
        for off in [(a, b, c) for a in (-1, 0, 1) for b in (-1, 0, 1) for c in (-1, 0, 1) if (a, b, c) > (0, 0, 0)]:
            nb = np.ravel_multi_index((idx - lo + 1 + np.asarray(off)).T, tuple(shape))
            pos = np.minimum(np.searchsorted(lin_sorted, nb), n - 1)
            hit = lin_sorted[pos] == nb
            rows.append(np.flatnonzero(hit))
            cols.append(order[pos[hit]])
            w.append(np.full(int(hit.sum()), float(np.linalg.norm(off)) * self.resolution_m))
        # the leader voxels of each tree are its sources (a path beyond another tree's leader is that tree's)
        owner_seed = np.full(n, -1, dtype=np.int64)
        for k, tid in enumerate(ids):
            t = np.asarray(trunks[tid], dtype=np.float64)
            near = np.hypot(centers[:, 0] - t[0], centers[:, 1] - t[1]) <= self.leader_radius_m
            owner_seed[near & (owner_seed < 0)] = k
        seeds = np.flatnonzero(owner_seed >= 0)
        if len(seeds) == 0:
            return centers, np.full(n, -1, dtype=np.int64), np.full(n, np.inf)
        r, c, ww = np.concatenate(rows), np.concatenate(cols), np.concatenate(w)
        g = coo_matrix((ww, (r, c)), shape=(n, n)).tocsr()
        dist, _, src = dijkstra(g, directed=False, indices=seeds, return_predecessors=True, min_only=True)
        owner = np.where(src >= 0, owner_seed[np.maximum(src, 0)], -1)
        owner[~np.isfinite(dist)] = -1
        return centers, owner, dist

    def assign(self, points_row: np.ndarray, trunks: dict[str, tuple[float, float]]) -> list[WoodAssignment]:
        """The tree each point (n, 3; row frame, m) is on (module docstring)."""
        from scipy.spatial import cKDTree

        from pipeline.row.rowmap import nearest_tree

        pts = np.asarray(points_row, dtype=np.float64).reshape(-1, 3)
        ids = list(trunks)
        key = tuple(sorted((k, tuple(map(float, v))) for k, v in trunks.items()))
        if self._labels is None or self._labels.get("key") != key:
            self._labels = {"key": key, "value": self._label(trunks)}
        centers, owner, dist = self._labels["value"]
        reached = np.flatnonzero(owner >= 0)
        out = []
        tree = cKDTree(centers[reached]) if len(reached) else None
        for p in pts:
            if tree is not None:
                d, j = tree.query(p, k=1, distance_upper_bound=self.attach_m)
                if np.isfinite(d):
                    v = reached[int(j)]
                    out.append(WoodAssignment(ids[int(owner[v])], "wood", float(dist[v])))
                    continue
            out.append(WoodAssignment(nearest_tree(p[:2], trunks), "nearest trunk"))
        return out


__all__ = ["RowWood", "WoodAssignment"]
