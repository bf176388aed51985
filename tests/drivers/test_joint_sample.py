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


def test_a_still_arm_across_a_sampler_stall_is_known():
    """A busy machine starves the sampler while the arm waits at a viewpoint: across a gap of up to
    still_max_gap_ns with the arm at the same place (and still) on both sides, its state is that place; a gap over
    which it moved, one too long, or a moving sample on either side is still refused."""
    h = JointStateHistory(max_gap_ns=50 * MS, still_max_gap_ns=2000 * MS)
    q = np.array([0.1, -0.2, 0.3, 0.0, 0.5, 1.5])
    h.add_values(0, q, np.zeros(6))
    h.add_values(1500 * MS, q + 1e-7, np.zeros(6))           # 1.5 s later, still there
    s = h(700 * MS)
    assert s is not None and s.stamp_ns == 700 * MS
    np.testing.assert_array_equal(s.position, q)               # the sample before the trigger, exactly
    h.add_values(3600 * MS, q, np.zeros(6))                   # 2.1 s: too long a gap
    assert h(2500 * MS) is None
    moved = JointStateHistory(max_gap_ns=50 * MS)
    moved.add_values(0, q, np.zeros(6))
    moved.add_values(500 * MS, q + 0.01, np.zeros(6))         # it moved across the stall
    assert moved(250 * MS) is None
    moving = JointStateHistory(max_gap_ns=50 * MS)
    moving.add_values(0, q, np.full(6, 0.2))                  # the same place, but moving through it
    moving.add_values(500 * MS, q, np.zeros(6))
    assert moving(250 * MS) is None
    off = JointStateHistory(max_gap_ns=50 * MS, still_max_gap_ns=0)
    off.add_values(0, q)
    off.add_values(500 * MS, q)
    assert off(250 * MS) is None


def test_sample_validation():
    with pytest.raises(ValueError, match="velocity"):
        JointSample(0, np.zeros(6), np.zeros(5))
    with pytest.raises(ValueError, match="capacity"):
        JointStateHistory(capacity=1)
