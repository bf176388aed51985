"""Semantic fusion: the paper's rule (gamma 0.3, lambda 0.2) with an explicit UNSET state, applied only to
voxels occupied after the frame, and per-voxel aggregation that lets no background pixel erase a detection."""
from __future__ import annotations

import numpy as np
import pytest

from pipeline.mapping import CLASS_UNSET, MapConfig, SemanticOccupancyGrid
from pipeline.mapping.kernels import fuse_semantic

G, L = 0.3, 0.2


@pytest.mark.parametrize("old,new,expected", [
    ((CLASS_UNSET, 0.0), (0, 0.4), (0, 0.4)),            # no prior: take the observation
    ((CLASS_UNSET, 0.0), (-1, 0.5), (-1, 0.5)),
    ((1, 0.0), (0, 0.6), (0, 0.6)),                      # zero confidence counts as no prior
    ((0, 0.6), (0, 0.4), (0, 0.8)),                      # crook (class 0) is a real class: average + gamma
    ((1, 0.5), (1, 0.5), (1, 0.8)),
    ((1, 0.9), (1, 0.9), (1, 1.0)),                      # clipped to 1
    ((-1, 0.5), (0, 0.7), (0, 0.7 * 0.8)),               # mismatch, stronger wins, then penalty
    ((0, 0.6), (-1, 0.5), (0, 0.6 * 0.8)),               # mismatch, weaker loses, stored is penalised
    ((0, 0.5), (1, 0.5), (0, 0.5 * 0.8)),                # tie: stored label stays (strictly greater wins)
])
def test_fusion_rule_cases(old, new, expected):
    c, s = fuse_semantic(old[0], old[1], new[0], new[1], G, L, CLASS_UNSET)
    assert c == expected[0]
    assert s == pytest.approx(expected[1], abs=1e-12)


def _one_voxel_grid(**kw):
    return SemanticOccupancyGrid([0, 0, 0], [0.4, 0.4, 0.4], MapConfig(**kw))


ORIGIN = np.array([0.2, 0.2, 0.02])
TARGET = np.array([0.21, 0.21, 0.33])   # voxel (5, 5, 8)
VOXEL = (5, 5, 8)


def _hit(grid, cls, conf, n=1, jitter=0.0, rng=None):
    rng = rng or np.random.default_rng(0)
    pts = TARGET + rng.uniform(-jitter, jitter, (n, 3))
    return grid.integrate(pts, np.broadcast_to(cls, n), np.broadcast_to(conf, n), np.zeros(n, bool), ORIGIN)


def test_repeated_crook_observations_are_boosted_not_treated_as_unset():
    g = _one_voxel_grid()
    _hit(g, 0, 0.6)
    assert (g.class_ids[VOXEL], g.confidences[VOXEL]) == (0, pytest.approx(0.6))
    _hit(g, 0, 0.6)
    assert (g.class_ids[VOXEL], g.confidences[VOXEL]) == (0, pytest.approx(0.9))
    _hit(g, -1, 0.5)  # background weaker than the fused crook: the crook stays, penalised
    assert (g.class_ids[VOXEL], g.confidences[VOXEL]) == (0, pytest.approx(0.72))


def test_background_pixels_in_the_same_voxel_cannot_erase_a_detection():
    """UPSTREAM.md §7.5: 20 background points at conf 0.5 share the voxel with one canker point at 0.35."""
    rng = np.random.default_rng(1)
    pts = TARGET + rng.uniform(-0.009, 0.009, (21, 3))
    cls = np.r_[np.full(10, -1), 1, np.full(10, -1)]
    conf = np.r_[np.full(10, 0.5), 0.35, np.full(10, 0.5)]
    g = _one_voxel_grid()
    st = g.integrate(pts, cls, conf, np.zeros(21, bool), ORIGIN)
    assert st.hits == 1 and st.semantic_updates == 1
    assert (g.class_ids[VOXEL], g.confidences[VOXEL]) == (1, pytest.approx(0.35))
    # The paper's aggregation (max confidence regardless of class) loses it:
    paper = _one_voxel_grid(detection_priority=False)
    paper.integrate(pts, cls, conf, np.zeros(21, bool), ORIGIN)
    assert paper.class_ids[VOXEL] == -1


def test_highest_confidence_detection_represents_the_voxel():
    g = _one_voxel_grid()
    rng = np.random.default_rng(2)
    pts = TARGET + rng.uniform(-0.009, 0.009, (3, 3))
    g.integrate(pts, [0, 1, 0], [0.4, 0.8, 0.8], np.zeros(3, bool), ORIGIN)
    assert (g.class_ids[VOXEL], g.confidences[VOXEL]) == (1, pytest.approx(0.8))  # first of the tie wins


def test_semantics_only_on_voxels_occupied_after_the_frame():
    g = _one_voxel_grid()
    # Carve the target voxel free three times (rays through it to a farther point).
    far = np.array([0.21, 0.21, 0.38])
    for _ in range(3):
        g.integrate([far], [0], [0.9], [False], ORIGIN)
    assert g.state()[VOXEL] == 1
    st = _hit(g, 1, 0.9)  # one hit: log-odds 3 * -0.405 + 0.847 < 0, still free
    assert st.hits == 1 and st.semantic_updates == 0
    assert g.class_ids[VOXEL] == CLASS_UNSET and g.confidences[VOXEL] == 0
    assert np.all(g.class_ids[g.free_mask()] == CLASS_UNSET)


def test_free_only_points_never_occupy_or_label():
    g = _one_voxel_grid()
    st = g.integrate([TARGET], [1], [0.9], [True], ORIGIN)  # within range but flagged free-only
    assert st.hits == 0 and st.semantic_updates == 0
    assert g.state()[VOXEL] == 0  # its own voxel is the ray's end: not carved either
    assert g.state()[5, 5, 4] == 1
    assert np.all(g.class_ids == CLASS_UNSET)


def test_invalid_points_are_dropped():
    g = _one_voxel_grid()
    pts = np.array([[np.nan, 0.1, 0.1], [0.1, np.inf, 0.1], TARGET, TARGET + [0.04, 0, 0]])
    st = g.integrate(pts, [0, 0, 0, 0], [0.5, 0.5, 0.0, 0.5], [False] * 4, ORIGIN)
    assert st.points_dropped == 3 and st.hits == 1
    assert g.state()[VOXEL] != 2 and g.state()[6, 5, 8] == 2


def test_integrate_rejects_mismatched_lengths():
    g = _one_voxel_grid()
    with pytest.raises(ValueError, match="confidences: must have one entry per point"):
        g.integrate(np.zeros((3, 3)), [0, 0, 0], [0.5], [False] * 3, ORIGIN)
    with pytest.raises(ValueError, match="origin"):
        g.integrate(np.zeros((1, 3)), [0], [0.5], [False], [0, 0])


def test_points_beyond_octomaps_key_range_are_dropped():
    """Keys must lie in [-32768, 32767] (OctoMap's 16-bit keys): 2 km away at 0.04 m is out of range."""
    g = _one_voxel_grid()
    pts = np.array([[2000.0, 0.1, 0.1], [0.1, -2000.0, 0.1], [0.1, 0.1, 1e30], TARGET])
    st = g.integrate(pts, [0, 0, 0, 0], [0.5] * 4, [False] * 4, ORIGIN)
    assert st.points_dropped == 3 and st.hits == 1
