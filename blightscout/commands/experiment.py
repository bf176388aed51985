"""`blightscout experiment`: the paper's simulated experiment, its table and its two figures."""
from __future__ import annotations

import argparse
from pathlib import Path

from pipeline.planning.planner import PLANNER_NAMES

from blightscout.experiment import RunSpec, aggregate, default_jobs, run_detectors, run_experiment, write_outputs


def build_specs(trees: list[int], planners: list[str], runs: int, first_seed: int = 0) -> list[RunSpec]:
    """Every (tree, planner, seed) of the experiment. Run r uses seed r, first_seed <= r < first_seed + runs, and
    writes run_<r>/, so runs of several seed ranges can share one experiment directory. With tree 0 the seed
    also draws the random tree."""
    return [RunSpec(tree=t, planner=p, run=r, seed=r)
            for t in trees for p in planners for r in range(first_seed, first_seed + runs)]


def run(args: argparse.Namespace) -> int:
    trees = [int(t) for t in args.trees.split(",") if t.strip()]
    planners = [p.strip() for p in args.planners.split(",") if p.strip()]
    bad = [p for p in planners if p not in PLANNER_NAMES]
    if bad:
        print(f"--planners: unknown planner(s) {', '.join(bad)} ({', '.join(PLANNER_NAMES)})")
        return 2
    specs = build_specs(trees, planners, args.runs, args.first_seed)
    if args.address and args.backend != "ray":
        print("--address: only with --backend ray")
        return 2
    out = Path(args.out)
    if args.first_seed < 0:
        print(f"--first-seed: must be >= 0, got {args.first_seed}")
        return 2
    jobs = args.jobs or default_jobs()
    where = f"{jobs} parallel processes"
    if args.backend == "ray":
        from blightscout.experiment_ray import RAY_HINT, ray_available

        if not ray_available():
            print(RAY_HINT)   # one line, before any run starts
            return 2
        where = f"Ray tasks on {args.address}" if args.address else f"Ray tasks on a local Ray with {jobs} CPUs"
    print(f"experiment: {len(specs)} SIMULATED runs ({len(trees)} trees x {len(planners)} planners x {args.runs}), "
          f"{args.views} viewpoints each, {where} -> {out}")

    def progress(done: int, total: int, spec: RunSpec, state: str) -> None:
        print(f"[{done}/{total}] tree {spec.tree} {spec.planner} run {spec.run}: {state}", flush=True)

    overrides = {}
    for text in args.set or []:
        from blightscout.config import parse_override
        from blightscout.config_loader import merge

        overrides = merge(overrides, parse_override(text))
    results = run_experiment(specs, out, args.views, args.config, jobs, overrides or None, progress,
                             backend=args.backend, address=args.address)
    failed = [(s, st) for s, st in results if st.startswith("failed")]
    table = write_outputs(out, aggregate(out, specs, args.views), args.views, trees, run_detectors(out, specs))
    print(table)
    print(f"wrote {out / 'experiment_table.md'}, experiment_f1.png, experiment_coverage.png")
    if failed:
        print(f"{len(failed)} run(s) failed; rerun the same command to retry them")
        return 1
    return 0
