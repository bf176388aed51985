"""`blightscout experiment`: the paper's simulated experiment and its report (tables beside the paper's, 95 % intervals,
the pairing per (tree, seed), figures); `--report-only`: the report of an existing experiment directory."""
from __future__ import annotations

import argparse
from pathlib import Path

from pipeline.planning.factory import PLANNER_NAMES

from blightscout.commands.common import override_layers
from blightscout.config import load_config
from blightscout.config_loader import merge
from blightscout.experiment import RunSpec, default_jobs, discover_runs, run_experiment
from blightscout.experiment_report import ExperimentReportError, report

# the experiment's own defaults; the parser leaves these None so that --report-only can tell "not given"
RUN_DEFAULTS = {"trees": "1,2,3,4,5", "planners": "baseline,volumetric,semantic", "runs": 10, "first_seed": 0,
                "views": 30}


def _report(out: Path, views: int | None, specs: list[RunSpec] | None, reference: str | None) -> int:
    """Write the report; 0, or 2 with one line when there is nothing to report or no such reference."""
    try:
        print(report(out, views, specs, reference))
    except ExperimentReportError as e:
        print(e)
        return 2
    return 0


def build_specs(trees: list[int], planners: list[str], runs: int, first_seed: int = 0) -> list[RunSpec]:
    """Every (tree, planner, seed) of the experiment. Run r uses seed r, first_seed <= r < first_seed + runs, and
    writes run_<r>/, so runs of several seed ranges can share one experiment directory. With tree 0 the seed
    also draws the random tree. Seed-major order: an experiment stopped part-way has every tree and planner
    at the same seeds, so its runs still pair per (tree, seed)."""
    return [RunSpec(tree=t, planner=p, run=r, seed=r)
            for r in range(first_seed, first_seed + runs) for t in trees for p in planners]


def _report_rows(out: Path, views: int | None, specs: list, reference: str | None) -> int:
    """The report of row runs: the experiment's table over their trees (each tree one run of "tree k"), then
    the rows' own table (blightscout/experiment_rows.py row_summary)."""
    from blightscout.experiment_rows import row_summary, tree_specs, write_row_summary

    rc = _report(out, views, tree_specs(out, specs), reference)
    summary = row_summary(out, specs)
    if summary:
        print(write_row_summary(out, summary))
        print(f"rows: {out / 'row_summary.md'}, row_summary.json")
    return rc


def _report_only(args: argparse.Namespace) -> int:
    """The report of the run directories under --out, those of --trees/--planners/--first-seed/--runs where
    given."""
    out = Path(args.out)
    if not out.is_dir():
        print(f"--out: {out} is not a directory (the experiment directory to report)")
        return 2
    from blightscout.experiment_rows import discover_row_runs

    rows = discover_row_runs(out)
    if rows and (args.row is not None or not discover_runs(out)):
        rows = [s for s in rows if args.row is None or s.trees == args.row]
        if args.planners is not None:
            rows = [s for s in rows if s.planner in {p.strip() for p in args.planners.split(",")}]
        return _report_rows(out, args.views, rows, args.reference)
    specs = discover_runs(out)
    if args.trees is not None:
        trees = {int(t) for t in args.trees.split(",") if t.strip()}
        specs = [s for s in specs if s.tree in trees]
    if args.planners is not None:
        planners = {p.strip() for p in args.planners.split(",") if p.strip()}
        specs = [s for s in specs if s.planner in planners]
    if args.first_seed is not None or args.runs is not None:
        lo = args.first_seed or 0
        specs = [s for s in specs if s.seed >= lo and (args.runs is None or s.seed < lo + args.runs)]
    return _report(out, args.views, specs, args.reference)


def run(args: argparse.Namespace) -> int:
    if args.report_only:
        return _report_only(args)
    for name, value in RUN_DEFAULTS.items():
        if getattr(args, name) is None:
            setattr(args, name, value)
    trees = [int(t) for t in args.trees.split(",") if t.strip()]
    planners = [p.strip() for p in args.planners.split(",") if p.strip()]
    bad = [p for p in planners if p not in PLANNER_NAMES]
    if bad:
        print(f"--planners: unknown planner(s) {', '.join(bad)} ({', '.join(PLANNER_NAMES)})")
        return 2
    if args.first_seed < 0:
        print(f"--first-seed: must be >= 0, got {args.first_seed}")
        return 2
    sets = override_layers(args)          # over each run's own overrides (run_overrides), as in the runs
    load_config(args.config, [("--views", {"run": {"viewpoints": args.views}}), *sets])   # one line, before any run
    overrides: dict = {}
    for _flag, table in sets:
        overrides = merge(overrides, table)
    if args.row is not None:
        from blightscout.experiment_rows import build_row_specs

        try:
            specs = build_row_specs(args.row, planners, args.runs, args.first_seed)
        except ValueError as e:
            print(e)
            return 2
    else:
        specs = build_specs(trees, planners, args.runs, args.first_seed)
    if args.address and args.backend != "ray":
        print("--address: only with --backend ray")
        return 2
    out = Path(args.out)
    jobs = args.jobs or default_jobs()
    where = f"{jobs} parallel processes"
    if args.backend == "ray":
        from blightscout.experiment_ray import RAY_HINT, ray_available

        if not ray_available():
            print(RAY_HINT)   # one line, before any run starts
            return 2
        where = f"Ray tasks on {args.address}" if args.address else f"Ray tasks on a local Ray with {jobs} CPUs"
    if args.row is not None:
        print(f"experiment: {len(specs)} SIMULATED rows of {args.row} trees ({len(planners)} planners x {args.runs}), "
              f"at most {args.views} viewpoints per tree, {where} -> {out}")
    else:
        print(f"experiment: {len(specs)} SIMULATED runs ({len(trees)} trees x {len(planners)} planners x "
              f"{args.runs}), {args.views} viewpoints each, {where} -> {out}")

    def progress(done: int, total: int, spec, state: str) -> None:
        what = f"row of {spec.trees} trees" if args.row is not None else f"tree {spec.tree}"
        print(f"[{done}/{total}] {what} {spec.planner} run {spec.run}: {state}", flush=True)

    results = run_experiment(specs, out, args.views, args.config, jobs, overrides or None, progress,
                             backend=args.backend, address=args.address)
    failed = [(s, st) for s, st in results if st.startswith("failed")]
    rc = _report_rows(out, args.views, specs, args.reference) if args.row is not None else \
        _report(out, args.views, specs, args.reference)
    if failed:
        print(f"{len(failed)} run(s) failed; rerun the same command to retry them")
        return 1
    return rc
