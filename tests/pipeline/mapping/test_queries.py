"""Grid queries: clusters, coverage, frontiers, low-confidence voxels, sampled ray casting, summaries."""
from __future__ import annotations

import numpy as np
import pytest

from pipeline.mapping import CLASS_UNSET, MapConfig, SemanticOccupancyGrid


def _grid(roi_min=(0, 0, 0), roi_max=(0.39, 0.39, 0.39), **kw):
    return SemanticOccupancyGrid(roi_min, roi_max, MapConfig(**kw))


def _set(g, idx, state, cls=CLASS_UNSET, conf=0.0):
    idx = tuple(np.atleast_2d(idx).T)
    g.observed[idx] = True
    g.log_odds[idx] = 2.0 if state == "occ" else -1.0
    g.class_ids[idx] = cls
    g.confidences[idx] = conf


def test_clusters_are_6_connected_per_class():
    g = _grid()
    _set(g, [[1, 1, 1], [2, 1, 1], [2, 2, 1]], "occ", 0, 0.5)     # crook, 3 voxels 6-connected
    g.confidences[2, 2, 1] = 0.8
    _set(g, [[3, 3, 2]], "occ", 0, 0.4)                           # diagonal to (2,2,1): separate cluster
    _set(g, [[1, 1, 2], [1, 1, 3]], "occ", 1, 0.9)                # canker touching the crook: own cluster
    _set(g, [[6, 6, 6]], "occ", -1, 0.9)                          # background: never a cluster
    _set(g, [[7, 7, 7]], "occ")                                   # unlabelled: never a (crook) cluster
    _set(g, [[8, 8, 8]], "free", 0, 0.9)                          # free voxels are not clusters
    cl = g.clusters()
    assert sorted((c.class_id, c.voxel_count) for c in cl) == [(0, 1), (0, 3), (1, 2)]
    big = next(c for c in cl if c.voxel_count == 3)
    np.testing.assert_allclose(big.centroid, g.index_to_center([[1, 1, 1], [2, 1, 1], [2, 2, 1]]).mean(0))
    assert big.mean_confidence == pytest.approx(0.6) and big.max_confidence == pytest.approx(0.8)
    assert sorted(c.voxel_count for c in g.clusters(min_size=2)) == [2, 3]
    assert sorted(c.class_id for c in g.clusters(min_confidence=0.55)) == [0, 1]
    cfg_filtered = SemanticOccupancyGrid(g.roi_min, g.roi_max, MapConfig(cluster_min_voxels=3))
    cfg_filtered.observed[:] = g.observed
    cfg_filtered.log_odds[:] = g.log_odds
    cfg_filtered.class_ids[:] = g.class_ids
    assert [c.voxel_count for c in cfg_filtered.clusters()] == [3]


def test_coverage_counts_only_voxel_centres_inside_the_roi_and_never_exceeds_one():
    # ROI edges off the voxel lattice: the key-inclusive box has voxels whose centres lie outside.
    g = _grid((0.01, 0.01, 0.01), (0.21, 0.21, 0.21))
    assert g.shape == (6, 6, 6)
    c = g.counts()
    assert c.roi_voxels == 5 ** 3 and c.total == 6 ** 3
    assert g.coverage() == 0.0
    g.observed[:] = True
    assert g.coverage() == 1.0
    g.observed[:] = False
    g.observed[0, :, :] = True       # centres at x = 0.02 (inside) ...
    g.observed[5, :, :] = True       # ... and x = 0.22 (outside: not counted)
    assert g.coverage() == pytest.approx(25 / 125)


def test_frontiers_paper_text_and_code_variants():
    g = _grid()
    n = g.shape[0]
    _set(g, [[i, j, k] for i in range(n) for j in range(n) for k in range(3)], "free")
    _set(g, [[4, 4, 2]], "occ")
    # Plane z=2 borders unknown z=3: all of it is frontier (occupied included by default).
    f = g.frontier_mask()
    assert f[:, :, 2].all() and not f[:, :, :2].any()
    assert not g.frontier_mask(include_occupied=False)[4, 4, 2]
    assert len(g.frontier_voxels()) == n * n
    # Neighbours outside the grid are not unknown: a fully known grid has no frontier.
    g.observed[:] = True
    assert not g.frontier_mask().any()


def test_low_confidence_voxels():
    g = _grid()
    _set(g, [[1, 1, 1]], "occ", 0, 0.3)
    _set(g, [[2, 2, 2]], "occ", 1, 0.9)
    _set(g, [[3, 3, 3]], "occ", -1, 0.2)
    _set(g, [[4, 4, 4]], "free", 0, 0.1)
    assert len(g.low_confidence_voxels(1.0)) == 3                   # tau 1.0: every occupied voxel
    np.testing.assert_allclose(g.low_confidence_voxels(0.5, include_background=False),
                               g.index_to_center([[1, 1, 1]]))
    assert len(g.low_confidence_voxels(0.5)) == 2


def test_sampled_rays_follow_the_papers_marching():
    g = _grid((0, 0, 0), (0.39, 0.39, 0.39))
    _set(g, [[i, 5, 5] for i in range(0, 4)], "free")
    _set(g, [[6, 5, 5]], "occ", 1, 0.7)
    o = np.array([[-0.19, 0.22, 0.22], [-0.19, 0.22, 0.22], [0.5, 0.22, 0.22]])
    d = np.array([[1.0, 0, 0], [0, 0, 1.0], [1.0, 0, 0]])
    r = g.cast_rays(o, d, 0.84 + 1e-9, 0.04)
    # Ray 0: samples at x = -0.19, -0.15, ..., outside ignored, 4 free voxels, voxels 4 and 5 unknown, hit at 6.
    assert r.hit.tolist() == [True, False, False]
    assert r.unknown_count[0] == 2 and r.hit_class[0] == 1 and r.hit_confidence[0] == pytest.approx(0.7)
    np.testing.assert_array_equal(r.hit_index[0], [6, 5, 5])
    assert r.hit_distance_m[0] == pytest.approx(0.44)
    assert r.unknown_count[1] == 0                               # never enters the box
    assert r.unknown_count[2] == 0 and r.hit_class[2] == CLASS_UNSET  # starts beyond the box
    # Ray up the z axis from inside: samples z = 0.10 .. 0.38 (voxels 2..9), stops when leaving the box.
    r2 = g.cast_rays([[0.22, 0.22, 0.1]], [[0, 0, 1.0]], 0.84 + 1e-9, 0.04)
    assert r2.unknown_count[0] == 8 and not r2.hit[0]
    _set(g, [[5, 5, 5]], "free")
    assert g.cast_rays([[0.22, 0.22, 0.1]], [[0, 0, 1.0]], 0.84 + 1e-9, 0.04).unknown_count[0] == 7


def test_dda_rays_count_unknown_voxels_and_stop_at_the_box():
    g = _grid((0, 0, 0), (0.39, 0.39, 0.39))
    r = g.cast_rays([[-0.3, 0.22, 0.22]], [[1.0, 0, 0]], 2.0)
    assert not r.hit[0] and r.unknown_count[0] == 10
    _set(g, [[3, 5, 5]], "occ", 0, 0.25)
    r = g.cast_rays([[-0.3, 0.22, 0.22]], [[1.0, 0, 0]], 2.0)
    assert r.hit[0] and r.unknown_count[0] == 3 and r.hit_class[0] == 0
    assert r.hit_distance_m[0] == pytest.approx(0.44)
    r = g.cast_rays([[-0.3, 0.22, 0.22]], [[1.0, 0, 0]], 0.42)  # hit voxel centre at 0.44 m: beyond range
    assert not r.hit[0] and r.unknown_count[0] == 3


def test_summary_and_voxel_list():
    g = _grid()
    _set(g, [[1, 1, 1], [1, 1, 2]], "occ", 1, 0.6)
    _set(g, [[3, 3, 3]], "free")
    s = g.summary()
    assert (s.occupied, s.free, s.unknown) == (2, 1, 1000 - 3)
    assert s.coverage == pytest.approx(3 / 1000) and len(s.clusters) == 1
    vl = g.voxel_list()
    assert vl.centers.shape == (2, 3) and vl.centers.dtype == np.float32
    assert vl.class_ids.dtype == np.int8 and vl.class_ids.tolist() == [1, 1]
    assert len(g.voxel_list(include_free=True).states) == 3
    np.testing.assert_array_equal(g.lookup([[0.06, 0.06, 0.06], [0.14, 0.14, 0.14], [5, 5, 5]]), [2, 1, 0])


def test_config_validation_names_the_field():
    with pytest.raises(ValueError, match="prob_hit: must be in"):
        MapConfig(prob_hit=0.4)
    with pytest.raises(ValueError, match="max_range_m"):
        MapConfig(max_range_m=float("inf"))
    with pytest.raises(ValueError, match="background_class_id"):
        MapConfig(background_class_id=CLASS_UNSET)
    with pytest.raises(ValueError, match="unknown keys"):
        MapConfig.from_dict({"resolution": 0.04})
    with pytest.raises(ValueError, match="roi_max: must be > roi_min"):
        SemanticOccupancyGrid([0, 0, 0], [1, 0, 1])


def test_bus_messages_round_trip_through_protobuf_bytes():
    from bus import messages

    from pipeline.mapping.messages import summary_message, voxel_list_message

    g = _grid()
    _set(g, [[1, 1, 1], [1, 1, 2]], "occ", 1, 0.6)
    _set(g, [[5, 5, 5]], "occ", -1, 0.5)
    m = messages.MapSummary.FromString(summary_message(g.summary(), 123, 4).SerializeToString())
    assert (m.stamp_ns, m.viewpoint, m.occupied, m.unknown) == (123, 4, 3, 997)
    assert len(m.clusters) == 1 and m.clusters[0].class_id == 1 and m.clusters[0].voxel_count == 2
    assert m.clusters[0].centroid.z == pytest.approx(g.index_to_center([[1, 1, 1], [1, 1, 2]]).mean(0)[2])
    v = messages.VoxelList.FromString(voxel_list_message(g.voxel_list(), 5).SerializeToString())
    np.testing.assert_array_equal(np.frombuffer(v.centers, "<f4").reshape(-1, 3), g.voxel_list().centers)
    assert np.frombuffer(v.class_ids, np.int8).tolist() == [1, 1, -1]
