"""A dense voxel grid TEST DOUBLE with the ray-casting and query surface planning needs.

It stands in for pipeline.mapping.grid.SemanticOccupancyGrid only in planning unit tests, so the planners
are tested against hand-built maps whose gains can be computed by hand. Ray marching follows the paper's
code (UPSTREAM.md §2.4 item 7): samples at t = i * step for t <= max_range; samples before the ray enters
the ROI are skipped; the ray stops at the first sample that leaves the ROI after being inside, or at the
first occupied sample (a hit, which contributes its confidence).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

UNKNOWN, FREE, OCCUPIED = 0, 1, 2


@dataclass
class RayCastResultDouble:
    unknown_count: np.ndarray
    hit: np.ndarray
    hit_confidence: np.ndarray
    hit_class: np.ndarray
    hit_index: np.ndarray


class DenseGridDouble:
    """ROI box voxelised at `res` (voxel i spans roi_min + [i, i+1) * res); all unknown at first."""

    def __init__(self, roi_min, roi_max, res: float = 0.04):
        self.roi_min = np.asarray(roi_min, dtype=float)
        self.roi_max = np.asarray(roi_max, dtype=float)
        self.res = res
        self.shape = tuple(int(round(v)) for v in (self.roi_max - self.roi_min) / res)
        self.state = np.zeros(self.shape, dtype=np.int8)
        self.conf = np.zeros(self.shape, dtype=np.float64)
        self.cls = np.full(self.shape, -2, dtype=np.int64)
        self.cast_calls = 0

    # -- editing -------------------------------------------------------------------------------
    def box_index(self, lo, hi):
        a = np.clip(np.floor((np.asarray(lo, dtype=float) - self.roi_min) / self.res + 1e-9).astype(int), 0, self.shape)
        b = np.clip(np.ceil((np.asarray(hi, dtype=float) - self.roi_min) / self.res - 1e-9).astype(int), 0, self.shape)
        return tuple(slice(int(i), int(j)) for i, j in zip(a, b))

    def set_box(self, lo, hi, state, conf=0.0, cls=-1):
        s = self.box_index(lo, hi)
        self.state[s] = state
        self.conf[s] = conf
        self.cls[s] = cls

    def centers(self, mask):
        idx = np.argwhere(mask)
        return self.roi_min + (idx + 0.5) * self.res

    # -- the queries planning uses ------------------------------------------------------------------
    def cast_rays(self, origins, directions, max_range_m, step_m):
        self.cast_calls += 1
        o = np.asarray(origins, dtype=float)
        d = np.asarray(directions, dtype=float)
        n = len(o)
        unknown = np.zeros(n, dtype=np.int64)
        hit = np.zeros(n, dtype=bool)
        hconf = np.zeros(n)
        hcls = np.full(n, -2, dtype=np.int64)
        hidx = np.full((n, 3), -1, dtype=np.int64)
        n_steps = int(np.floor(max_range_m / step_m + 1e-9)) + 1
        alive = np.ones(n, dtype=bool)
        entered = np.zeros(n, dtype=bool)
        shape = np.array(self.shape)
        for i in range(n_steps):
            p = o + d * (i * step_m)
            idx = np.floor((p - self.roi_min) / self.res).astype(np.int64)
            inside = np.all((idx >= 0) & (idx < shape), axis=1)
            alive &= ~(entered & ~inside)
            entered |= inside & alive
            act = alive & inside
            if not act.any():
                if not alive.any():
                    break
                continue
            ii = idx[act]
            st = self.state[ii[:, 0], ii[:, 1], ii[:, 2]]
            rows = np.flatnonzero(act)
            unknown[rows[st == UNKNOWN]] += 1
            occ_rows = rows[st == OCCUPIED]
            occ_idx = ii[st == OCCUPIED]
            hit[occ_rows] = True
            hconf[occ_rows] = self.conf[occ_idx[:, 0], occ_idx[:, 1], occ_idx[:, 2]]
            hcls[occ_rows] = self.cls[occ_idx[:, 0], occ_idx[:, 1], occ_idx[:, 2]]
            hidx[occ_rows] = occ_idx
            alive[occ_rows] = False
        return RayCastResultDouble(unknown, hit, hconf, hcls, hidx)

    def _unknown_neighbour(self):
        u = self.state == UNKNOWN
        nb = np.zeros_like(u)
        for ax in range(3):
            for sh in (1, -1):
                r = np.roll(u, sh, axis=ax)
                sl = [slice(None)] * 3
                sl[ax] = slice(0, 1) if sh == 1 else slice(-1, None)
                r[tuple(sl)] = False  # outside the ROI is not unknown
                nb |= r
        return nb

    def frontier_voxels(self, include_occupied=True):
        known = (self.state == FREE) | ((self.state == OCCUPIED) if include_occupied else False)
        return self.centers(known & self._unknown_neighbour())

    def low_confidence_voxels(self, tau):
        return self.centers((self.state == OCCUPIED) & (self.conf <= tau))
