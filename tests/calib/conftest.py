"""Shared SIMULATED scenes of the calibration tests."""
from __future__ import annotations

import numpy as np
import pytest


@pytest.fixture(scope="session")
def markers_ahead():
    """Factory: ``make(T_map_cam, ids)`` -> {id: T_map_marker} with the markers 12 cm apart (and 2 cm
    steps down), 0.5 m ahead of a camera at ``T_map_cam``, facing it."""
    def make(T_map_cam: np.ndarray, ids: list[int]) -> dict[int, np.ndarray]:
        markers = {}
        for k, mid in enumerate(ids):
            T = np.eye(4)
            T[:3, :3] = T_map_cam[:3, :3]
            T[:3, 3] = T_map_cam[:3, 3] + T_map_cam[:3, :3] @ np.array([(k - 1) * 0.12, 0.02 * k, 0.5])
            markers[mid] = T
        return markers
    return make
