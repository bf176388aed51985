"""Obstacle maps for the robot-model tests."""
from __future__ import annotations

import numpy as np


def voxel_block(center, half_cells: int, v: float = 0.04) -> np.ndarray:
    """Centres of a cube of (2 half_cells + 1)^3 voxels of size v around `center` (snapped to the lattice)."""
    g = np.arange(-half_cells, half_cells + 1) * v
    C = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    return C + np.round(np.asarray(center) / v) * v
