"""Semantic occupancy map: integration and ray casting against OctoMap (octomap-python) in the same run.

`python -m benchmarks map [--repeat N] [--skip-full] [--threshold]`

Clouds are SIMULATED depth images seen from a camera outside the tree-1 ROI box, looking into it:
- inspection: a wavy surface 0.4-0.8 m away with ~18 % background pixels at 5 m (the paper's cloud node
  puts background there; flagged free-only);
- background 30 %: the same surface with 30 % of the pixels (random) at 5 m behind the tree;
- random ranges: every pixel at a uniform random range in [0.05, 5] m (hits inside and outside the box,
  far points cut at max range), no free-only flags;
at 448x224 (the paper's processing resolution) and 1440x1080 (full sensor). Both maps get the same float64
points and origin; OctoMap runs `insertPointCloud(points, origin, 0.9, lazy_eval=True, discretize=True)`
plus `updateInnerOccupancy()` (the paper's call, the same semantics as the grid). "default" is the grid as
configured (MapConfig.parallel_min_items/points decide serial or parallel), "1 thread" never goes parallel,
"all threads" always does. Each repetition times every grid configuration and OctoMap back to back (the
two sides see the same machine: a shared one drifts), a multi-threaded configuration right after one
untimed call of it (on a VM an idle second core takes milliseconds to wake, which is not the kernels' time);
times are the min and median over --repeat repetitions (the min is the least disturbed run); "min CPU ms"
is the calling thread's CPU time, given for the single-threaded runs (grid "1 thread", OctoMap): on a
machine loaded by others it still compares the two implementations' work, where wall-clock ratios mostly
measure who got the cores. Agreement = share of grid voxels whose unknown/free/occupied state equals
OctoMap's, and the largest log-odds difference.

Ray casting: the planner's batch (990 candidate poses x 32 rays) through a mapped grid, in the exact DDA
mode (OctoMap castRay's semantics) and the paper's sampled mode (22 samples, 0.04 m). The fair baselines
are OctoMap's own traversals in C++ loops (benchmarks/octomap_native.py: castRay, and the paper's marching
with search() per sample), timed inside C++; castRay from a Python loop is shown for reference.

--threshold: serial vs parallel times of the kernels over job sizes (the data behind
MapConfig.parallel_min_items and parallel_min_points).
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from benchmarks.common import print_table

ROI_MIN = np.array([-0.55, -1.55, 0.1])
ROI_MAX = np.array([0.55, -0.45, 2.0])
ORIGIN = np.array([0.03, -0.25, 1.2])
CLOUDS = ("inspection", "background 30%", "random ranges")
N_POSES, RAYS_PER_POSE = 990, 32


def simulated_cloud(width: int, height: int, seed: int = 0, kind: str = "inspection"
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(points (N,3) map frame, class_ids, free_only) of a SIMULATED depth image seen from ORIGIN along -y."""
    if kind not in CLOUDS:
        raise ValueError(f"kind: must be one of {CLOUDS}, got {kind!r}")
    rng = np.random.default_rng(seed)
    hf, vf = np.tan(np.radians(30.0)), np.tan(np.radians(23.5))
    u, v = np.meshgrid(np.linspace(-hf, hf, width), np.linspace(-vf, vf, height))
    u, v = u.reshape(-1), v.reshape(-1)
    ray = np.stack([-u, -np.ones_like(u), -v], -1)
    ray /= np.linalg.norm(ray, axis=1)[:, None]
    depth = 0.6 + 0.15 * np.sin(9 * u) * np.cos(7 * v) + 0.05 * np.sin(31 * u + 17 * v)
    depth += rng.normal(0, 0.005, depth.shape)
    if kind == "inspection":
        background = (np.sin(13 * u) * np.sin(11 * v) + 0.3 * rng.standard_normal(u.size)) > 0.55
    elif kind == "background 30%":
        background = rng.random(u.size) < 0.3
    else:
        background = np.zeros(u.size, dtype=bool)
        depth = rng.uniform(0.05, 5.0, u.size)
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


def _configs():
    from pipeline.mapping import MapConfig
    return {"default": MapConfig(), "1 thread": MapConfig(parallel_min_items=2**62, parallel_min_points=2**62),
            "all threads": MapConfig(parallel_min_items=0, parallel_min_points=0)}


def _ms(times) -> tuple[str, str]:
    return f"{min(times) * 1e3:.2f}", f"{np.median(times) * 1e3:.2f}"


def _time_once(fn, warm: bool = False):
    """(fn's result, wall seconds, the calling thread's CPU seconds) of one call of fn; `warm`: after one
    untimed call (wakes numba's worker threads, and on a VM the idle core under them: not the kernels' time)."""
    if warm:
        fn()
    t0, c0 = time.perf_counter(), time.thread_time()
    result = fn()
    return result, time.perf_counter() - t0, time.thread_time() - c0


def bench_integration(width: int, height: int, kind: str, repeat: int) -> list[list[object]]:
    from pipeline.mapping import SemanticOccupancyGrid

    pts, cls, bg = simulated_cloud(width, height, kind=kind)
    n = len(pts)
    conf = np.where(bg, 0.5, 0.6)
    origin = ORIGIN.copy()
    configs = _configs()
    cfg = configs["default"]
    grid = SemanticOccupancyGrid(ROI_MIN, ROI_MAX, cfg)
    grid.integrate(pts, cls, conf, bg, origin)  # JIT warm-up (cache) and the agreement frame
    for c in configs.values():
        SemanticOccupancyGrid(ROI_MIN, ROI_MAX, c).integrate(pts, cls, conf, bg, origin)
    # Each repetition runs every grid configuration and OctoMap once, back to back: this machine's speed drifts
    # (a shared VM: the same call varies 2x over seconds), so the two sides are timed in the same moments.
    timings, cpu = {name: [] for name in configs}, {name: [] for name in configs}
    octo, octo_cpu = [], []
    for _ in range(repeat):
        for name, c in configs.items():
            def integrate(c=c):
                g = SemanticOccupancyGrid(ROI_MIN, ROI_MAX, c)
                g.integrate(pts, cls, conf, bg, origin)
                return g
            g, wall, thread_cpu = _time_once(integrate, warm=name != "1 thread")
            timings[name].append(wall)
            cpu[name].append(thread_cpu)
            np.testing.assert_array_equal(g.log_odds, grid.log_odds)  # same map whatever the threads

        def octomap_insert():
            tree = _octree(cfg)
            tree.insertPointCloud(pts, origin, cfg.max_range_m, True, True)
            tree.updateInnerOccupancy()
            return tree
        t, wall, thread_cpu = _time_once(octomap_insert)
        octo.append(wall)
        octo_cpu.append(thread_cpu)
    obs, lo = _octomap_states(t, grid)
    agree = np.mean((obs == grid.observed) & ((obs & (lo >= 0)) == grid.occupied_mask()))
    both = obs & grid.observed
    dl = float(np.abs(lo[both] - grid.log_odds[both]).max()) if both.any() else 0.0
    label = f"{kind} {width}x{height}"
    rows = []
    for name, times in timings.items():
        serial = name == "1 thread"
        rows.append([label, f"grid ({name})", n, *_ms(times), f"{min(cpu[name]) * 1e3:.2f}" if serial else "",
                     f"{min(octo) / min(times):.1f}x", f"{np.median(octo) / np.median(times):.1f}x",
                     f"{min(octo_cpu) / min(cpu[name]):.1f}x" if serial else "",
                     f"{100 * agree:.4f}% (max |dL| {dl:.0e})" if name == "default" else "same map"])
    rows.append([label, "octomap insertPointCloud", n, *_ms(octo), f"{min(octo_cpu) * 1e3:.2f}", "1.0x", "1.0x",
                 "1.0x", "reference"])
    return rows


def planner_batch(seed: int = 1):
    """(grid mapped from three simulated clouds, origins (R,3), directions (R,3)) of the planner's batch."""
    from pipeline.mapping import MapConfig, SemanticOccupancyGrid

    grid = SemanticOccupancyGrid(ROI_MIN, ROI_MAX, MapConfig())
    for k in range(3):
        pts, cls, bg = simulated_cloud(448, 224, seed=k)
        shift = np.array([0.1 * (k - 1), 0, 0.1 * (k - 1)])
        grid.integrate(pts + shift, cls, np.full(len(pts), 0.6), bg, ORIGIN + shift)
    rng = np.random.default_rng(seed)
    n_rays = N_POSES * RAYS_PER_POSE
    origins = np.repeat(ORIGIN + rng.normal(0, 0.1, (N_POSES, 3)), RAYS_PER_POSE, axis=0)
    dirs = np.array([0, -1.0, 0]) + rng.normal(0, 0.35, (n_rays, 3))
    return grid, origins.astype(np.float32).astype(np.float64), dirs.astype(np.float32).astype(np.float64)


def _time(fn, repeat: int, cpu: list[float] | None = None) -> list[float]:
    """Wall seconds of `repeat` calls of fn (after one untimed call); the calling thread's CPU seconds of each
    are appended to `cpu` if given."""
    fn()
    out = []
    for _ in range(repeat):
        _, wall, thread_cpu = _time_once(fn)
        out.append(wall)
        if cpu is not None:
            cpu.append(thread_cpu)
    return out


def bench_rays(repeat: int) -> list[list[object]]:
    from pipeline.mapping import SemanticOccupancyGrid

    from benchmarks import octomap_native

    grid, origins, dirs = planner_batch()
    n_rays = len(origins)
    step, mr_dda = 0.04, 0.9
    mr_smp = 0.84 + 1e-9  # the planner's call: 22 samples at t = 0, 0.04, ..., 0.84
    grids = {}
    for name, c in _configs().items():
        g = SemanticOccupancyGrid(ROI_MIN, ROI_MAX, c)
        g._log_odds[:], g._observed[:] = grid._log_odds, grid._observed
        grids[name] = g
    idx = np.argwhere(grid.observed)
    centers, values = grid.index_to_center(idx), grid.log_odds[tuple(idx.T)]
    try:
        lib = octomap_native.load()
        tree = octomap_native.NativeOcTree(lib, grid.cfg, centers, values)
    except octomap_native.NativeUnavailable as e:
        print(f"(C++ baseline skipped: {e})")
        tree = None
    kmax = grid.key_min + np.array(grid.shape) - 1
    for g in grids.values():  # JIT warm-up
        g.cast_rays(origins, dirs, mr_dda)
        g.cast_rays(origins, dirs, mr_smp, step)
    # Each repetition times every grid configuration and the C++ baselines back to back (see bench_integration).
    t_dda, t_smp = {k: [] for k in grids}, {k: [] for k in grids}
    cpu_dda, cpu_smp = [], []  # of the 1-thread runs
    native_cast, native_cast_cpu, native_march, native_march_cpu = [], [], [], []
    for _ in range(repeat):
        for k, g in grids.items():
            for times, cpus, args in ((t_dda, cpu_dda, (mr_dda,)), (t_smp, cpu_smp, (mr_smp, step))):
                _, wall, thread_cpu = _time_once(lambda g=g, args=args: g.cast_rays(origins, dirs, *args),
                                                 warm=k != "1 thread")
                times[k].append(wall)
                if k == "1 thread":
                    cpus.append(thread_cpu)
        if tree is not None:
            wall, cpu, hit_c, _ = tree.cast_rays(origins, dirs, mr_dda)
            native_cast.append(wall)
            native_cast_cpu.append(cpu)
            wall, cpu, unk_m, hit_m = tree.march_rays(origins, dirs, step, 22, grid.key_min, kmax)
            native_march.append(wall)
            native_march_cpu.append(cpu)
    if tree is not None:
        tree.close()
    dda = grid.cast_rays(origins, dirs, mr_dda)
    smp = grid.cast_rays(origins, dirs, mr_smp, step)
    rows = []

    def ratios(base, base_cpu, times, name, cpu_list):
        if not base:
            return ["", "-", "-", ""]
        serial = name == "1 thread"
        return [f"{min(cpu_list) * 1e3:.2f}" if serial else "", f"{min(base) / min(times):.1f}x",
                f"{np.median(base) / np.median(times):.1f}x", f"{min(base_cpu) / min(cpu_list):.1f}x" if serial else ""]

    for name, times in t_dda.items():
        agree = (f"hits {100 * np.mean(hit_c == dda.hit):.3f}% = castRay ({int(dda.hit.sum())})"
                 if native_cast and name == "default" else "")
        rows.append([f"grid DDA exact ({name})", n_rays, *_ms(times),
                     *ratios(native_cast, native_cast_cpu if native_cast else None, times, name, cpu_dda), agree])
    if native_cast:
        rows.append(["octomap castRay, C++ loop", n_rays, *_ms(native_cast), f"{min(native_cast_cpu) * 1e3:.2f}",
                     "1.0x", "1.0x", "1.0x", "fair baseline (DDA)"])
    tree_py = _octree(grid.cfg)
    for c, v in zip(centers, values):
        tree_py.updateNode(c, float(v), True)
    tree_py.updateInnerOccupancy()
    end = np.zeros(3)
    t0 = time.perf_counter()
    hits_py = np.array([tree_py.castRay(origins[i], dirs[i], end, True, mr_dda) for i in range(n_rays)], dtype=bool)
    t_py = time.perf_counter() - t0
    rows.append(["octomap castRay, Python loop", n_rays, f"{t_py * 1e3:.1f}", "", "", "", "", "",
                 f"hits {100 * np.mean(hits_py == dda.hit):.3f}% = grid (~2 us/call of Python)"])
    for name, times in t_smp.items():
        agree = (f"unknown {100 * np.mean(unk_m == smp.unknown_count):.3f}%, hits "
                 f"{100 * np.mean(hit_m == smp.hit):.3f}% = paper marching" if native_march and name == "default"
                 else "")
        rows.append([f"grid sampled, paper ({name})", n_rays, *_ms(times),
                     *ratios(native_march, native_march_cpu if native_march else None, times, name, cpu_smp), agree])
    if native_march:
        rows.append(["paper marching (search/sample), C++", n_rays, *_ms(native_march),
                     f"{min(native_march_cpu) * 1e3:.2f}", "1.0x", "1.0x", "1.0x", "fair baseline (sampled)"])
    return rows


def bench_threshold(repeat: int) -> list[list[object]]:
    """Serial vs parallel kernel times over job sizes: rays (both modes) and integrated points."""
    from pipeline.mapping import SemanticOccupancyGrid

    grid, origins, dirs = planner_batch()
    cfgs = _configs()
    rows = []
    for n in (250, 500, 1000, 2000, 4000, 8000, 16000, 31680):
        for mode, args in (("DDA", (0.9,)), ("sampled", (0.84 + 1e-9, 0.04))):
            t = {}
            for name in ("1 thread", "all threads"):
                g = SemanticOccupancyGrid(ROI_MIN, ROI_MAX, cfgs[name])
                g._log_odds[:], g._observed[:] = grid._log_odds, grid._observed
                t[name] = _time(lambda g=g: g.cast_rays(origins[:n], dirs[:n], *args), repeat)
            rows.append([f"rays {mode}", n, f"{min(t['1 thread']) * 1e3:.3f}", f"{min(t['all threads']) * 1e3:.3f}",
                         f"{min(t['1 thread']) / min(t['all threads']):.2f}x"])
    for w, h in ((112, 56), (224, 112), (448, 224), (640, 480), (1440, 1080)):
        pts, cls, bg = simulated_cloud(w, h, kind="background 30%")
        conf = np.where(bg, 0.5, 0.6)
        t = {}
        for name in ("1 thread", "all threads"):
            def run(c=cfgs[name]):
                SemanticOccupancyGrid(ROI_MIN, ROI_MAX, c).integrate(pts, cls, conf, bg, ORIGIN)
            t[name] = _time(run, repeat)
        rows.append(["points (background 30%)", len(pts), f"{min(t['1 thread']) * 1e3:.3f}",
                     f"{min(t['all threads']) * 1e3:.3f}", f"{min(t['1 thread']) / min(t['all threads']):.2f}x"])
    return rows


def main(argv: list[str]) -> None:
    ap = argparse.ArgumentParser(prog="python -m benchmarks map", description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=7, help="timed repetitions per method (min and median)")
    ap.add_argument("--skip-full", action="store_true", help="skip the 1440x1080 clouds")
    ap.add_argument("--threshold", action="store_true", help="only the serial/parallel sweep over job sizes")
    args = ap.parse_args(argv)
    import numba

    from pipeline.mapping import MapConfig

    c = MapConfig()
    threads = (f"numba threads {numba.get_num_threads()}, parallel from {c.parallel_min_items} rays / "
               f"{c.parallel_min_points} points")
    if args.threshold:
        print_table(f"serial vs parallel kernels ({threads}; min of {args.repeat})",
                    ["job", "items", "1 thread ms", "all threads ms", "speed-up"], bench_threshold(args.repeat),
                    packages=["numba"])
        return
    rows = []
    sizes = [(448, 224)] if args.skip_full else [(448, 224), (1440, 1080)]
    for w, h in sizes:
        for kind in CLOUDS:
            rows += bench_integration(w, h, kind, args.repeat)
    print_table(f"map integration, SIMULATED clouds, ROI tree 1 at 0.04 m, max range 0.9 m ({threads}; "
                f"{args.repeat} runs)",
                ["cloud", "method", "points", "min ms", "median ms", "min CPU ms", "octomap/grid (min)", "(median)",
                 "(CPU)", "state agreement"], rows, packages=["numba", "octomap-python"])
    print()
    print_table(f"planner ray casting, {N_POSES} poses x {RAYS_PER_POSE} rays ({threads}; {args.repeat} runs)",
                ["method", "rays", "min ms", "median ms", "min CPU ms", "baseline/grid (min)", "(median)", "(CPU)",
                 "agreement"],
                bench_rays(args.repeat), packages=["numba", "octomap-python"])
