"""SIMULATED stereo renderer throughput: stereo pairs/s at 720x540 and 1440x1080 (goal: a 720x540 pair < 0.5 s
on 2 cores).

``python -m benchmarks render [--repeat N] [--tree N] [--threads T]``: renders benchmark tree N from a
robot-like viewpoint (0.55 m from the trunk) and reports per-pair wall time (median, p90), pairs/s and
Mrays/s (two rays per pixel pair), plus the one-off costs (tree generation, scene build + ray cache).
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from benchmarks.common import percentile_ms, print_table, time_calls


def main(argv: list[str]) -> None:
    ap = argparse.ArgumentParser(prog="python -m benchmarks render", description=__doc__)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--tree", type=int, default=1)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args(argv)

    from calib.stereo_model import load_rig_stereo_model
    from mocks.sim.benchmark_trees import benchmark_tree
    from mocks.sim.renderer import RenderOptions, StereoRenderer, look_at

    t0 = time.perf_counter()
    tree = benchmark_tree(args.tree)
    t_tree = time.perf_counter() - t0
    sm = load_rig_stereo_model()
    tx, ty = tree.trunk_xy
    T = look_at([tx + 0.03, ty + 0.55, 1.0], [tx, ty, 0.95])
    rows = []
    for w, h in ((720, 540), (1440, 1080)):
        t0 = time.perf_counter()
        r = StereoRenderer(tree, sm, w, h, RenderOptions(threads=args.threads))
        t_init = time.perf_counter() - t0
        try:
            samples = time_calls(lambda: r.render(T), repeat=args.repeat, warmup=1)
        finally:
            r.close()
        med = float(np.median(samples))
        rows.append([f"{w}x{h}", len(tree.mesh.faces), args.threads, round(t_init * 1e3, 1),
                     round(percentile_ms(samples, 50), 1), round(percentile_ms(samples, 90), 1),
                     round(1.0 / med, 2), round(2 * w * h / med / 1e6, 2)])
    print_table(f"SIMULATED stereo render (benchmark tree {args.tree}; tree generation {t_tree * 1e3:.0f} ms)",
                ["size", "triangles", "threads", "init ms", "pair p50 ms", "pair p90 ms", "pairs/s", "Mrays/s"],
                rows, packages=["embreex", "trimesh", "numba", "opencv-python-headless"])
