"""The grid against OctoMap itself (octomap-python) on the same clouds and origins.

OctoMap runs unbounded (no BBX: its BBX mode never carves free space from a camera outside the box,
PERCEPTION.md §1.3) with insertPointCloud(discretize=True, maxrange=0.9); its leaves restricted to the
grid's box must equal the grid voxel for voxel: same unknown/free/occupied states, same log-odds.
"""
from __future__ import annotations

import numpy as np
import pytest

from pipeline.mapping import MapConfig, SemanticOccupancyGrid

from .octomap_reference import insert, leaves_on_grid, octree_for

ROI_MIN = np.array([-0.5, -1.5, 0.1])
ROI_MAX = np.array([0.5, -0.5, 1.2])


def _random_cloud(rng, origin, n, r_max=1.3):
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1)[:, None]
    return origin + d * rng.uniform(0.02, r_max, n)[:, None]


def _surface_cloud(rng, origin, h=40, w=60):
    """A depth-image-like wavy surface in front of a camera looking along -y, plus background pixels
    placed at 5 m (beyond max range: free space only, as the paper's cloud node does)."""
    u, v = np.meshgrid(np.linspace(-0.6, 0.6, w), np.linspace(-0.45, 0.45, h))
    ray = np.stack([u, -np.ones_like(u), v], -1).reshape(-1, 3)
    ray /= np.linalg.norm(ray, axis=1)[:, None]
    depth = 0.55 + 0.1 * np.sin(7 * u.reshape(-1)) * np.cos(5 * v.reshape(-1)) + rng.normal(0, 0.01, u.size)
    background = rng.random(u.size) < 0.3
    depth[background] = 5.0
    return origin + ray * depth[:, None], background


def _assert_same(grid, tree):
    obs, lo = leaves_on_grid(tree, grid)
    assert obs.sum() > 100, "scene too small to mean anything"
    np.testing.assert_array_equal(grid.observed, obs)
    np.testing.assert_array_equal(grid.occupied_mask(), obs & (lo >= 0))
    np.testing.assert_allclose(grid.log_odds[obs], lo[obs], atol=1e-5, rtol=0)


@pytest.mark.parametrize("seed", range(5))
def test_random_scenes_match_octomap_including_origins_outside_the_box(seed):
    rng = np.random.default_rng(seed)
    cfg = MapConfig()
    grid = SemanticOccupancyGrid(ROI_MIN, ROI_MAX, cfg)
    tree = octree_for(cfg)
    outside = 0
    for _ in range(4):
        origin = rng.uniform(ROI_MIN - 0.5, ROI_MAX + 0.5)
        outside += int(np.any(origin < ROI_MIN) or np.any(origin > ROI_MAX))
        pts = _random_cloud(rng, origin, 2500)
        n = len(pts)
        grid.integrate(pts, np.zeros(n, int), np.full(n, 0.6), np.zeros(n, bool), origin)
        insert(tree, pts, origin, cfg.max_range_m)
    assert outside >= 1, "the scene must include an origin outside the box"
    _assert_same(grid, tree)


def test_camera_outside_box_surface_with_far_background_matches_octomap():
    """The inspection geometry: camera outside the ROI looking in, background flagged free-only at 5 m."""
    rng = np.random.default_rng(7)
    cfg = MapConfig()
    grid = SemanticOccupancyGrid(ROI_MIN, ROI_MAX, cfg)
    tree = octree_for(cfg)
    for origin in ([0.0, -0.3, 0.7], [0.2, -0.25, 0.5], [-0.1, -0.35, 0.9]):
        origin = np.array(origin)
        assert np.any(origin > ROI_MAX)
        pts, bg = _surface_cloud(rng, origin)
        cls = np.where(bg, -1, 0)
        grid.integrate(pts, cls, np.full(len(pts), 0.5), bg, origin)
        insert(tree, pts, origin, cfg.max_range_m)
    _assert_same(grid, tree)
    assert grid.occupied_mask().sum() > 50 and grid.free_mask().sum() > 500


def test_other_parameters_match_octomap():
    """Different resolution, probabilities and max range: still voxel-exact."""
    rng = np.random.default_rng(3)
    cfg = MapConfig(resolution_m=0.05, prob_hit=0.8, prob_miss=0.3, clamp_min=0.2, clamp_max=0.9, max_range_m=0.6)
    grid = SemanticOccupancyGrid(ROI_MIN, ROI_MAX, cfg)
    tree = octree_for(cfg)
    origin = (ROI_MIN + ROI_MAX) / 2
    for _ in range(6):  # repeated frames from one origin drive voxels into the clamps
        pts = _random_cloud(rng, origin + rng.normal(0, 0.02, 3), 1500, r_max=0.8)
        grid.integrate(pts, np.ones(len(pts), int), np.full(len(pts), 0.9), np.zeros(len(pts), bool), origin)
        insert(tree, pts, origin, cfg.max_range_m)
    _assert_same(grid, tree)
    lo = grid.log_odds[grid.observed]
    assert np.isclose(lo.min(), np.float32(cfg.clamp_min_log))


def test_cast_rays_matches_octomap_castray():
    """DDA cast_rays against OctoMap castRay(ignoreUnknownCells=True) on a tree holding the grid's voxels."""
    rng = np.random.default_rng(11)
    cfg = MapConfig()
    grid = SemanticOccupancyGrid(ROI_MIN, ROI_MAX, cfg)
    for _ in range(3):
        origin = rng.uniform(ROI_MIN, ROI_MAX)
        pts = _random_cloud(rng, origin, 6000, r_max=0.5)
        grid.integrate(pts, np.zeros(len(pts), int), np.full(len(pts), 0.6), np.zeros(len(pts), bool), origin)
    tree = octree_for(cfg)
    idx = np.argwhere(grid.observed)
    for c, v in zip(grid.index_to_center(idx), grid.log_odds[tuple(idx.T)]):
        tree.updateNode(c, float(v), True)
    tree.updateInnerOccupancy()
    n = 3000
    origins = rng.uniform(ROI_MIN - 0.3, ROI_MAX + 0.3, (n, 3)).astype(np.float32).astype(np.float64)
    dirs = rng.normal(size=(n, 3)).astype(np.float32).astype(np.float64)
    res = grid.cast_rays(origins, dirs, 0.9)
    end = np.zeros(3)
    hits = np.array([tree.castRay(origins[i], dirs[i], end, True, 0.9) for i in range(n)])
    assert 0.2 * n < hits.sum() < 0.9 * n
    np.testing.assert_array_equal(res.hit, hits)
    for i in np.flatnonzero(hits)[:500]:
        tree.castRay(origins[i], dirs[i], end, True, 0.9)
        np.testing.assert_array_equal(grid.world_to_index(end[None])[0][0], res.hit_index[i])


def test_origin_outside_box_carves_free_space_inside():
    """Rays from a camera outside the ROI enter it; OctoMap's own BBX mode would carve nothing."""
    grid = SemanticOccupancyGrid([0, 0, 0], [0.4, 0.4, 0.4])
    origin = np.array([0.2, 0.2, -0.3])
    pts = np.array([[0.2, 0.2, 0.3], [0.2, 0.2, 0.5]])  # in the box at 0.6 m; beyond the box at 0.8 m
    st = grid.integrate(pts, [0, 0], [0.5, 0.5], [False, False], origin)
    assert st.hits == 1
    column = grid.state()[5, 5, :]
    np.testing.assert_array_equal(column, [1] * 7 + [2] + [1, 1, 1][: grid.shape[2] - 8])


def test_max_range_cuts_rays_and_drops_the_endpoint():
    grid = SemanticOccupancyGrid([0, 0, 0], [2.0, 0.2, 0.2])
    origin = np.array([0.01, 0.1, 0.1])
    st = grid.integrate([[0.97, 0.1, 0.1]], [0], [0.5], [False], origin)  # centre at 0.99 m > 0.9 m
    assert st.hits == 0 and grid.occupied_mask().sum() == 0
    free_x = np.flatnonzero(grid.free_mask()[:, 2, 2])
    assert free_x.min() == 0 and free_x.max() == 21  # the cut end (0.91 m) lies in voxel 22, excluded


def test_parallel_kernels_give_identical_maps_and_rays():
    """Thresholds 0 force the chunked parallel kernels; results must equal the serial ones."""
    rng = np.random.default_rng(21)
    never = 2 ** 62
    serial = SemanticOccupancyGrid(ROI_MIN, ROI_MAX, MapConfig(parallel_min_items=never, parallel_min_points=never))
    parallel = SemanticOccupancyGrid(ROI_MIN, ROI_MAX, MapConfig(parallel_min_items=0, parallel_min_points=0))
    for n in (4000, 40000, 4000):  # 40000 points: several keying chunks (8: a multiple of CHUNK_MULTIPLE)
        origin = rng.uniform(ROI_MIN - 0.3, ROI_MAX + 0.3)
        pts = _random_cloud(rng, origin, n)
        cls = rng.integers(-1, 2, len(pts))
        conf = rng.uniform(0.2, 1.0, len(pts))
        fo = rng.random(len(pts)) < 0.2
        a = serial.integrate(pts, cls, conf, fo, origin)
        b = parallel.integrate(pts, cls, conf, fo, origin)
        assert (a.hits, a.free_updates, a.semantic_updates, a.rays, a.endpoint_voxels) == \
            (b.hits, b.free_updates, b.semantic_updates, b.rays, b.endpoint_voxels)
    for name in ("log_odds", "observed", "class_ids", "confidences"):
        np.testing.assert_array_equal(getattr(serial, name), getattr(parallel, name))
    o = rng.uniform(ROI_MIN, ROI_MAX, (2000, 3))
    d = rng.normal(size=(2000, 3))
    for step in (None, 0.04):
        ra, rb = serial.cast_rays(o, d, 0.9, step), parallel.cast_rays(o, d, 0.9, step)
        for f in ("unknown_count", "hit", "hit_index", "hit_class", "hit_confidence", "hit_distance_m"):
            np.testing.assert_array_equal(getattr(ra, f), getattr(rb, f))


def test_lattice_aligned_rays_tie_break_like_octomap():
    """Rays through voxel corners and along grid lines (DDA ties) from origins on the lattice, outside and
    inside the box: integration and castRay must break ties exactly as OctoMap does."""
    cfg = MapConfig()
    res = cfg.resolution_m
    grid = SemanticOccupancyGrid(ROI_MIN, ROI_MAX, cfg)
    tree = octree_for(cfg)
    dirs = np.array([[a, b, c] for a in (-2, -1, 0, 1, 2) for b in (-2, -1, 0, 1, 2) for c in (-1, 0, 1)
                     if (a, b, c) != (0, 0, 0)], dtype=np.float64)
    dirs /= np.linalg.norm(dirs, axis=1)[:, None]
    for origin in ([0.0, -0.4, 0.6], [0.2, -1.0, 0.4], [-0.52, -1.52, 0.08]):  # corner points: k * res
        origin = np.array(origin)
        pts = np.concatenate([origin + dirs * r for r in (0.3, 0.5, 0.7, 1.0)])
        grid.integrate(pts, np.zeros(len(pts), int), np.full(len(pts), 0.5), np.zeros(len(pts), bool), origin)
        insert(tree, pts, origin, cfg.max_range_m)
    _assert_same(grid, tree)
    rtree = octree_for(cfg)
    idx = np.argwhere(grid.observed)
    for c, v in zip(grid.index_to_center(idx), grid.log_odds[tuple(idx.T)]):
        rtree.updateNode(c, float(v), True)
    rtree.updateInnerOccupancy()
    origins = np.repeat(np.array([[0.0, -0.2, 0.6], [0.1, -0.9, 0.5], [res * 3, -res * 20, res * 12]]), len(dirs), 0)
    d = np.tile(dirs, (3, 1))
    res_ = grid.cast_rays(origins, d, 0.9)
    end = np.zeros(3)
    for i in range(len(d)):
        h = rtree.castRay(origins[i], d[i], end, True, 0.9)
        assert bool(h) == bool(res_.hit[i]), i
        if h:
            np.testing.assert_array_equal(grid.world_to_index(end[None])[0][0], res_.hit_index[i])
    assert res_.hit.sum() > 20


def _benchmark_cloud(kind, w=112, h=56, seed=0):
    from benchmarks.map import ORIGIN, simulated_cloud
    pts, cls, bg = simulated_cloud(w, h, seed=seed, kind=kind)
    return pts, cls, bg, ORIGIN.copy()


@pytest.mark.parametrize("kind", ["background 30%", "random ranges"])
def test_worst_case_clouds_of_the_benchmark_match_octomap(kind):
    """The benchmark's worst cases (30 % background at 5 m; random ranges 0.05-5 m, inside and far outside the
    box and beyond max range) from a camera outside the box, two frames: voxel-exact."""
    from benchmarks.map import ROI_MAX as BMAX
    from benchmarks.map import ROI_MIN as BMIN
    cfg = MapConfig()
    grid = SemanticOccupancyGrid(BMIN, BMAX, cfg)
    tree = octree_for(cfg)
    for seed, shift in ((0, 0.0), (1, 0.07)):
        pts, cls, bg, origin = _benchmark_cloud(kind, seed=seed)
        origin = origin + shift
        pts = pts + shift
        grid.integrate(pts, cls, np.where(bg, 0.5, 0.6), bg, origin)
        insert(tree, pts, origin, cfg.max_range_m)
    _assert_same(grid, tree)


def test_box_entry_jump_equals_the_step_by_step_walk_and_cast():
    """walk_free / castRay jump a ray from outside straight to its first voxel in the grid; the result must
    equal the plain DDA walked step by step from the origin, also for rays along grid lines, through voxel
    corners (exact DDA ties) and ending just before, at or just inside the box."""
    from pipeline.mapping import kernels as k
    rng = np.random.default_rng(5)
    cfg = MapConfig()
    grid = SemanticOccupancyGrid(ROI_MIN, ROI_MAX, cfg)
    res, rf, kmin, shape = grid.resolution_m, grid._res_factor, grid.key_min, grid._shape_arr
    lat = np.array([[a, b, c] for a in (-2, -1, 0, 1, 2) for b in (-2, -1, 0, 1, 2) for c in (-2, -1, 0, 1, 2)
                    if (a, b, c) != (0, 0, 0)], dtype=np.float64)
    n_jumped = 0
    for trial in range(3000):
        if trial % 3 == 0:  # a lattice origin and a lattice direction: DDA ties everywhere
            o = np.round(rng.uniform(ROI_MIN - 0.4, ROI_MAX + 0.4) / res) * res
            d = lat[rng.integers(len(lat))]
        else:  # aimed at a point of the box
            o = rng.uniform(ROI_MIN - 0.6, ROI_MAX + 0.6)
            d = rng.uniform(ROI_MIN, ROI_MAX) - o
        d = d / np.linalg.norm(d)
        r = rng.choice([rng.uniform(0.01, 1.6), rng.uniform(0.1, 0.7)])
        o32 = o.astype(np.float32)
        e32 = (o + d * r).astype(np.float32)
        a = np.zeros(grid._n, np.uint8)
        b = np.zeros(grid._n, np.uint8)
        k.walk_free(*o32, *e32, res, rf, kmin, shape, a)
        k._walk_free_stepwise(*o32, *e32, res, rf, kmin, shape, b)
        np.testing.assert_array_equal(a, b, err_msg=f"walk {o32} -> {e32}")
        inside = np.all((o32 >= ROI_MIN) & (o32 <= ROI_MAX))
        n_jumped += int(a.any() and not inside)
    assert n_jumped > 1000, "too few rays from outside reached the grid to mean anything"
    # castRay: a random map, rays from outside (and inside) the box
    for _ in range(3):
        origin = rng.uniform(ROI_MIN, ROI_MAX)
        pts = _random_cloud(rng, origin, 3000, r_max=0.6)
        grid.integrate(pts, np.zeros(len(pts), int), np.full(len(pts), 0.6), np.zeros(len(pts), bool), origin)
    state = k.voxel_state(grid._observed, grid._log_odds, grid._f32["occ"])
    mr = 0.9
    safe_t = mr - res * 1.7320508075688772 - 1e-6
    n_hits = 0
    for trial in range(3000):
        if trial % 3 == 0:
            o = np.round(rng.uniform(ROI_MIN - 0.5, ROI_MAX + 0.5) / res) * res
            d = lat[rng.integers(len(lat))]
        else:
            o = rng.uniform(ROI_MIN - 0.8, ROI_MAX + 0.8)
            d = rng.uniform(ROI_MIN, ROI_MAX) - o
        o32, d32 = o.astype(np.float32), d.astype(np.float32)
        got = k._cast_one(*o32, *d32, mr * mr, safe_t, res, rf, kmin, shape, state)
        ref = k._cast_one_stepwise(*o32, *d32, mr * mr, safe_t, res, rf, kmin, shape, state)
        assert got[0] == ref[0] and got[4] == ref[4], (o32, d32, got, ref)
        if got[0]:
            assert got[1:4] == ref[1:4]
            n_hits += 1
    assert n_hits > 500


def test_one_ray_per_unique_endpoint_voxel_across_chunks():
    """Endpoints repeat across the fixed point chunks (a shuffled cloud with every point three times): still
    one ray per unique voxel key, in the grid and outside it, as OctoMap's discretize."""
    from pipeline.mapping import kernels
    rng = np.random.default_rng(9)
    grid = SemanticOccupancyGrid(ROI_MIN, ROI_MAX, MapConfig())
    origin = np.array([0.0, -0.3, 0.7])
    base = _random_cloud(rng, origin, 15000, r_max=3.0)
    pts = np.concatenate([base, base, base])[rng.permutation(3 * len(base))]
    assert len(pts) > 2 * kernels.POINT_CHUNK
    st = grid.integrate(pts, np.zeros(len(pts), int), np.full(len(pts), 0.6), np.zeros(len(pts), bool), origin)
    keys = np.floor(grid._res_factor * pts.astype(np.float32).astype(np.float64)).astype(np.int64)
    assert st.endpoint_voxels == len(np.unique(keys, axis=0))


def test_vector_lanes_walk_equals_the_step_by_step_walk():
    """The integration walks four rays at a time in vector lanes (kernels.walk_group4) from origins near the
    grid, and ray by ray with the box-entry jump from origins farther than FAR_VOXELS: both must mark the
    voxels of the step-by-step walk of every ray, also for lattice rays (DDA ties), rays that start and end
    in one voxel, end just before or inside the box, and ray counts that leave dead lanes."""
    from pipeline.mapping import kernels as k
    rng = np.random.default_rng(17)
    grid = SemanticOccupancyGrid(ROI_MIN, ROI_MAX, MapConfig())
    res, rf, kmin, shape = grid.resolution_m, grid._res_factor, grid.key_min, grid._shape_arr
    lat = np.array([[a, b, c] for a in (-2, -1, 0, 1, 2) for b in (-2, -1, 0, 1, 2) for c in (-2, -1, 0, 1, 2)
                    if (a, b, c) != (0, 0, 0)], dtype=np.float64)
    paths = {"lanes": 0, "jump": 0}
    for trial in range(60):
        far = trial % 4 == 3
        margin = 1.5 if far else 0.5
        o = rng.uniform(ROI_MIN - margin, ROI_MAX + margin)
        if trial % 3 == 0:
            o = np.round(o / res) * res
        o32 = o.astype(np.float32)
        n = int(rng.integers(1, 700))
        d = np.where(rng.random((n, 1)) < 0.3, lat[rng.integers(len(lat), size=n)],
                     rng.uniform(ROI_MIN, ROI_MAX, (n, 3)) - o)
        d /= np.linalg.norm(d, axis=1)[:, None]
        r = rng.choice([0.01, 0.05, 0.3, 0.9, 2.5], size=(n, 1)) * rng.uniform(0.5, 1.0, (n, 1))
        ends = (o + d * r).astype(np.float32)
        got = np.zeros(grid._n, np.uint8)
        k._walk_range(0, n, o32, ends, res, rf, kmin, shape, got)
        want = np.zeros(grid._n, np.uint8)
        for e in ends:
            k._walk_free_stepwise(*o32, *e, res, rf, kmin, shape, want)
        np.testing.assert_array_equal(got, want, err_msg=f"origin {o32}, {n} rays")
        key = np.floor(o32.astype(np.float64) * rf).astype(np.int64) - kmin
        outside = np.max(np.maximum(0, np.maximum(-key, key - (shape - 1))))
        paths["jump" if outside > k.FAR_VOXELS else "lanes"] += int(want.any())
    assert paths["lanes"] > 20 and paths["jump"] > 3, paths
