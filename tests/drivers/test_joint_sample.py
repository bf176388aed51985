"""Joint state at trigger time: interpolation and refusal across stalls."""
from __future__ import annotations

import numpy as np
import pytest

from drivers.joint_sample import JointSample, JointStateHistory

MS = 1_000_000


def test_interpolates_between_samples():
    h = JointStateHistory(max_gap_ns=50 * MS)
    for k in range(5):
        h.add_values(k * 10 * MS, np.full(6, k * 0.1), np.full(6, 1.0), [f"joint{i}" for i in range(1, 7)])
    s = h(25 * MS)
    assert s.stamp_ns == 25 * MS
    np.testing.assert_allclose(s.position, 0.25)
    np.testing.assert_allclose(s.velocity, 1.0)
    assert s.names[0] == "joint1"
    assert h.at(20 * MS).position[0] == pytest.approx(0.2)


def test_edges_and_gaps():
    h = JointStateHistory(max_gap_ns=50 * MS)
    assert h(0) is None
    h.add_values(0, np.zeros(6))
    h.add_values(200 * MS, np.ones(6))  # the stream stalled for 200 ms
    assert h(100 * MS) is None
    assert h(230 * MS).position[0] == 1.0  # shortly after the newest: hold it
    assert h(300 * MS) is None              # too far beyond: refuse a stale state
    h.add_values(100 * MS, np.full(6, 9.0))  # out of order: ignored
    assert len(h) == 2


def test_sample_validation():
    with pytest.raises(ValueError, match="velocity"):
        JointSample(0, np.zeros(6), np.zeros(5))
    with pytest.raises(ValueError, match="capacity"):
        JointStateHistory(capacity=1)
