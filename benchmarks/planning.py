"""Planning step time: candidate generation, information gain, feasibility (ms per NBV step).

`python -m benchmarks planning [--repeat N] [--reach-samples N]`

Scene: tree 1's ROI box (UPSTREAM.md §5.2) in the real SemanticOccupancyGrid after two SIMULATED
observations of a synthetic canopy (an ellipsoid shell of points at y ~ -1.0, a few labelled as symptoms)
from the home camera pose, so there are frontiers, occupied voxels and low-confidence targets. Candidates:
the paper's set (55 grid poses x 18 cap orientations = 990, plus 7 hemisphere views per k-means cluster).
Rays: the paper's 32-ray pattern and a centred 16 x 8 = 128-ray pattern (4x denser).

Feasibility is robot_model's (RobotFeasibility: reachability map pre-filter, multi-seed IK, collision check
against the map's occupied voxels). "prefilter" rows use the reachability map as the paper did (gains only
for reachable candidates); "all" rows skip the pre-filter so gains are computed for every candidate (the
~1000-candidate figure). Times are medians over --repeat steps after one warm-up step (numba compiled).
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from benchmarks.common import print_table


def _canopy_points(rng: np.random.Generator, n: int = 6000) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """SIMULATED canopy: points on an ellipsoid shell around (0, -1.0, 1.05) with radii (0.45, 0.35, 0.8),
    the robot-facing half; ~3% labelled crook/canker with confidence 0.35-0.9, the rest background 0.5."""
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    u[:, 1] = np.abs(u[:, 1])                       # robot side (+y)
    pts = np.array([0.0, -1.0, 1.05]) + u * np.array([0.45, 0.35, 0.8])
    cls = np.full(n, -1)
    conf = np.full(n, 0.5, dtype=np.float32)
    sym = rng.random(n) < 0.03
    cls[sym] = rng.integers(0, 2, sym.sum())
    conf[sym] = rng.uniform(0.35, 0.9, sym.sum()).astype(np.float32)
    return pts, cls, conf


class _NoPrefilter:
    """RobotFeasibility without the reachability pre-filter (every candidate gets a gain)."""

    def __init__(self, inner) -> None:
        self.inner = inner

    def check(self, T, q):
        return self.inner.check(T, q)

    def workspace_sphere(self):
        return self.inner.workspace_sphere()


def _outcome(decisions) -> str:
    """'view' or the stop reason of each timed step, e.g. 'view x3' or 'view x2, no_feasible_candidate x1'."""
    names = [getattr(d, "reason", "") if type(d).__name__ == "StopDecision" else "view" for d in decisions]
    return ", ".join(f"{n} x{names.count(n)}" for n in dict.fromkeys(names))


def main(argv: list[str]) -> None:
    ap = argparse.ArgumentParser(prog="python -m benchmarks planning", description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5, help="timed planning steps per row (default 5)")
    ap.add_argument("--reach-samples", type=int, default=300_000,
                    help="joint samples of the reachability map (default 300000; the paper used 1e7)")
    args = ap.parse_args(argv)

    from pipeline.mapping.grid import SemanticOccupancyGrid
    from pipeline.planning import (GainOptions, PlannerConfig, PlannerState, RayPatternOptions, RobotFeasibility,
                                   SelectionOptions, make_planner)
    from robot_model.collision import CollisionModel
    from robot_model.kinematics import RobotModel
    from robot_model.reachability import ReachabilityMap, ReachabilityOptions
    from robot_model.xarm6 import HOME_Q

    model = RobotModel()
    T0 = model.fk_camera(HOME_Q)
    grid = SemanticOccupancyGrid(np.array([-0.55, -1.55, 0.1]), np.array([0.55, -0.45, 2.0]))
    pts, cls, conf = _canopy_points(np.random.default_rng(0))
    for origin in (T0[:3, 3], T0[:3, 3] + np.array([0.25, 0.0, -0.3])):
        grid.integrate(pts, cls, conf, np.zeros(len(pts), bool), origin)
    collision = CollisionModel()
    collision.set_obstacles(grid.occupied_voxel_centers(), grid.resolution_m)
    t = time.perf_counter()
    reach = ReachabilityMap.build(options=ReachabilityOptions(n_samples=args.reach_samples))
    reach_build_s = time.perf_counter() - t
    robot = RobotFeasibility(model, collision, reach)

    patterns = {"paper 32": RayPatternOptions(),
                "centred 128 (4x)": RayPatternOptions(pattern="centered", grid_u=16, grid_v=8)}
    rows = []
    for planner_name in ("volumetric", "semantic", "informative"):
        for pat_name, pat in patterns.items():
            for filt_name, feas in (("prefilter", robot), ("all", _NoPrefilter(robot))):
                cfg = PlannerConfig(gain=GainOptions(rays=pat),
                                    selection=SelectionOptions(min_information_gain=0.0, max_feasibility_attempts=50))
                planner = make_planner(planner_name, cfg, feas)
                state = PlannerState(T0, HOME_Q, history=[T0])   # informative rates the views taken
                planner.next_viewpoint(grid, state)            # warm-up (numba, caches)
                samples = []
                for _ in range(args.repeat):
                    d = planner.next_viewpoint(grid, state)
                    samples.append(d)
                tm = {k: np.median([s.summary.timings_s.get(k, 0.0) for s in samples]) * 1e3
                      for k in ("generation", "gain", "feasibility", "total")}
                s = samples[-1].summary
                n_rays = planner.gain.num_rays
                rows.append([planner_name, pat_name, filt_name, s.n_generated, s.n_reachable, n_rays,
                             s.n_reachable * n_rays, float(np.median([x.summary.n_attempted for x in samples])),
                             tm["generation"], tm["gain"], tm["feasibility"], tm["total"],
                             _outcome(samples)])
    print_table(f"planning step (tree 1 ROI, SIMULATED canopy; reachability map {args.reach_samples} samples, "
                f"built in {reach_build_s:.1f} s; median of {args.repeat})",
                ["planner", "rays", "candidates", "generated", "scored", "rays/cand", "rays cast", "IK tries",
                 "generation ms", "gain ms", "feasibility ms", "total ms", "result"],
                rows, packages=["numba", "scipy", "pin"])


if __name__ == "__main__":
    import sys
    main(sys.argv[1:])
