"""Semantic occupancy map: integration and ray casting against OctoMap (octomap-python) in the same run.

`python -m benchmarks map [--repeat N] [--skip-full]`

Clouds are SIMULATED depth images (a wavy surface 0.4-0.8 m in front of a camera that sits outside the
tree-1 ROI box, 30 % background pixels at 5 m flagged free-only, as the paper's cloud node places them) at
448x224 (the paper's processing resolution) and 1440x1080 (full sensor). Both maps get the same float64
points and origin; OctoMap runs `insertPointCloud(points, origin, 0.9, lazy_eval=True, discretize=True)`
plus `updateInnerOccupancy()` (the paper's call, the same semantics as the grid) and, for reference, with
per-point rays (discretize=False). "default" runs one thread below MapConfig.parallel_min_items points
(robust on a busy machine), "all threads" forces the chunked parallel kernels. Agreement = share of grid
voxels whose unknown/free/occupied state is identical after one frame, and the largest log-odds difference.

Ray casting: the planner's batch (990 candidate poses x 32 rays, 0.9 m) through the mapped grid, in the
exact DDA mode and the paper's sampled mode, beside OctoMap `castRay(ignoreUnknownCells=True)` called in
a Python loop on a tree holding the grid's voxels, with the hit agreement.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from benchmarks.common import print_table

ROI_MIN = np.array([-0.55, -1.55, 0.1])
ROI_MAX = np.array([0.55, -0.45, 2.0])
ORIGIN = np.array([0.03, -0.25, 1.2])


def simulated_cloud(width: int, height: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(points (N,3) map frame, class_ids, free_only) of a SIMULATED depth image seen from ORIGIN along -y."""
    rng = np.random.default_rng(seed)
    hf, vf = np.tan(np.radians(30.0)), np.tan(np.radians(23.5))
    u, v = np.meshgrid(np.linspace(-hf, hf, width), np.linspace(-vf, vf, height))
    u, v = u.reshape(-1), v.reshape(-1)
    ray = np.stack([-u, -np.ones_like(u), -v], -1)
    ray /= np.linalg.norm(ray, axis=1)[:, None]
    depth = 0.6 + 0.15 * np.sin(9 * u) * np.cos(7 * v) + 0.05 * np.sin(31 * u + 17 * v)
    depth += rng.normal(0, 0.005, depth.shape)
    background = (np.sin(13 * u) * np.sin(11 * v) + 0.3 * rng.standard_normal(u.size)) > 0.55
    depth[background] = 5.0
    pts = ORIGIN + ray * depth[:, None]
    cls = np.where(~background & (rng.random(u.size) < 0.05), rng.integers(0, 2, u.size), -1)
    return pts, cls, background


def _octree(cfg):
    import octomap
    t = octomap.OcTree(cfg.resolution_m)
    t.setProbHit(cfg.prob_hit)
    t.setProbMiss(cfg.prob_miss)
    t.setClampingThresMin(cfg.clamp_min)
    t.setClampingThresMax(cfg.clamp_max)
    t.setOccupancyThres(cfg.occupancy_threshold)
    return t


def _octomap_states(t, grid) -> tuple[np.ndarray, np.ndarray]:
    observed = np.zeros(grid.shape, dtype=bool)
    lo = np.zeros(grid.shape, dtype=np.float32)
    first = grid.index_to_center([[0, 0, 0]])[0]
    last = grid.index_to_center([np.array(grid.shape) - 1])[0]
    for leaf in t.begin_leafs_bbx(first, last):
        idx, inside = grid.world_to_index(np.asarray(leaf.getCoordinate())[None])
        if inside[0]:
            observed[tuple(idx[0])] = True
            lo[tuple(idx[0])] = leaf.getValue()
    return observed, lo


def bench_integration(width: int, height: int, repeat: int) -> list[list[object]]:
    from pipeline.mapping import MapConfig, SemanticOccupancyGrid

    cfg = MapConfig()
    pts, cls, bg = simulated_cloud(width, height)
    n = len(pts)
    conf = np.where(bg, 0.5, 0.6)
    origin = ORIGIN.copy()
    grid = SemanticOccupancyGrid(ROI_MIN, ROI_MAX, cfg)
    grid.integrate(pts, cls, conf, bg, origin)  # JIT warm-up (cache) and the agreement frame
    timings = {}
    for name, c in (("grid (numba, default)", cfg), ("grid (numba, all threads)", MapConfig(parallel_min_items=0))):
        SemanticOccupancyGrid(ROI_MIN, ROI_MAX, c).integrate(pts, cls, conf, bg, origin)
        times = []
        for _ in range(repeat):
            g = SemanticOccupancyGrid(ROI_MIN, ROI_MAX, c)
            t0 = time.perf_counter()
            g.integrate(pts, cls, conf, bg, origin)
            times.append(time.perf_counter() - t0)
        timings[name] = times
    ours = timings["grid (numba, default)"]
    octo = {}
    for disc in (True, False):
        times = []
        for _ in range(repeat if disc else max(1, repeat // 2)):
            t = _octree(cfg)
            t0 = time.perf_counter()
            t.insertPointCloud(pts, origin, cfg.max_range_m, True, disc)
            t.updateInnerOccupancy()
            times.append(time.perf_counter() - t0)
            if disc:
                tree = t
        octo[disc] = times
    obs, lo = _octomap_states(tree, grid)
    agree_state = np.mean((obs == grid.observed) & ((obs & (lo >= 0)) == grid.occupied_mask()))
    both = obs & grid.observed
    dl = float(np.abs(lo[both] - grid.log_odds[both]).max()) if both.any() else 0.0
    best_ours, best_disc, best_rays = min(ours), min(octo[True]), min(octo[False])
    label = f"{width}x{height}"
    par = timings["grid (numba, all threads)"]
    return [
        [label, "grid (numba, default)", n, f"{best_ours * 1e3:.2f}", f"{np.median(ours) * 1e3:.2f}",
         f"{n / best_ours / 1e6:.2f}", "1.0x", f"{100 * agree_state:.4f}%", f"{dl:.1e}"],
        [label, "grid (numba, all threads)", n, f"{min(par) * 1e3:.2f}", f"{np.median(par) * 1e3:.2f}",
         f"{n / min(par) / 1e6:.2f}", f"{min(par) / best_ours:.2f}x", "identical", ""],
        [label, "octomap discretize", n, f"{best_disc * 1e3:.1f}", f"{np.median(octo[True]) * 1e3:.1f}",
         f"{n / best_disc / 1e6:.2f}", f"{best_disc / best_ours:.1f}x slower", "reference", ""],
        [label, "octomap per-point rays", n, f"{best_rays * 1e3:.1f}", f"{np.median(octo[False]) * 1e3:.1f}",
         f"{n / best_rays / 1e6:.2f}", f"{best_rays / best_ours:.1f}x slower", "(other semantics)", ""],
    ]


def bench_rays(repeat: int) -> list[list[object]]:
    from pipeline.mapping import MapConfig, SemanticOccupancyGrid

    cfg = MapConfig()
    grid = SemanticOccupancyGrid(ROI_MIN, ROI_MAX, cfg)
    rng = np.random.default_rng(1)
    for k in range(3):
        pts, cls, bg = simulated_cloud(448, 224, seed=k)
        shift = np.array([0.1 * (k - 1), 0, 0.1 * (k - 1)])
        grid.integrate(pts + shift, cls, np.full(len(pts), 0.6), bg, ORIGIN + shift)
    n_rays = 990 * 32
    origins = ORIGIN + rng.normal(0, 0.1, (n_rays, 3))
    dirs = np.array([0, -1.0, 0]) + rng.normal(0, 0.35, (n_rays, 3))
    origins = origins.astype(np.float32).astype(np.float64)
    dirs = dirs.astype(np.float32).astype(np.float64)
    grid.cast_rays(origins[:10], dirs[:10], 0.9)
    grid.cast_rays(origins[:10], dirs[:10], 0.84 + 1e-9, 0.04)
    t_dda, t_smp = [], []
    for _ in range(repeat):
        t0 = time.perf_counter()
        res = grid.cast_rays(origins, dirs, 0.9)
        t_dda.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        grid.cast_rays(origins, dirs, 0.84 + 1e-9, 0.04)
        t_smp.append(time.perf_counter() - t0)
    tree = _octree(cfg)
    idx = np.argwhere(grid.observed)
    for c, v in zip(grid.index_to_center(idx), grid.log_odds[tuple(idx.T)]):
        tree.updateNode(c, float(v), True)
    tree.updateInnerOccupancy()
    end = np.zeros(3)
    t_octo = np.inf
    for _ in range(2):
        t0 = time.perf_counter()
        hits = np.array([tree.castRay(origins[i], dirs[i], end, True, 0.9) for i in range(n_rays)], dtype=bool)
        t_octo = min(t_octo, time.perf_counter() - t0)
    agree = float(np.mean(hits == res.hit))
    bd, bs = min(t_dda), min(t_smp)
    return [
        ["grid cast_rays DDA (exact)", n_rays, f"{bd * 1e3:.2f}", f"{n_rays / bd / 1e6:.2f}", "1.0x",
         f"{100 * agree:.3f}% hits agree ({int(hits.sum())} hits)"],
        ["grid cast_rays sampled (paper)", n_rays, f"{bs * 1e3:.2f}", f"{n_rays / bs / 1e6:.2f}",
         f"(castRay {t_octo / bs:.1f}x slower)", "planner semantics (22 samples)"],
        ["octomap castRay (Python loop)", n_rays, f"{t_octo * 1e3:.1f}", f"{n_rays / t_octo / 1e6:.3f}",
         f"{t_octo / bd:.1f}x slower", "reference"],
    ]


def main(argv: list[str]) -> None:
    ap = argparse.ArgumentParser(prog="python -m benchmarks map", description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=3, help="timed repetitions per method (best is reported)")
    ap.add_argument("--skip-full", action="store_true", help="skip the 1440x1080 cloud")
    args = ap.parse_args(argv)
    import numba

    rows = bench_integration(448, 224, args.repeat)
    if not args.skip_full:
        rows += bench_integration(1440, 1080, args.repeat)
    print_table(f"map integration, SIMULATED clouds, ROI tree 1 at 0.04 m, max range 0.9 m "
                f"(numba threads {numba.get_num_threads()})",
                ["cloud", "method", "points", "best ms", "median ms", "Mpts/s", "vs grid", "state agreement",
                 "max |dL|"], rows, packages=["numba", "octomap-python"])
    print()
    print_table("planner ray casting, 990 poses x 32 rays, 0.9 m",
                ["method", "rays", "best ms", "Mrays/s", "vs grid", "agreement"], bench_rays(args.repeat),
                packages=["numba", "octomap-python"])
