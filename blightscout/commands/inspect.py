"""`blightscout inspect`: the perception-action loop."""
from __future__ import annotations

import argparse

from blightscout.commands.common import config_from_args
from blightscout.rundir import create_run_dir, write_status


def flag_overrides(args: argparse.Namespace) -> dict:
    run: dict = {}
    sim: dict = {}
    if args.planner:
        run["planner"] = args.planner
    if args.views is not None:
        run["viewpoints"] = args.views
    if args.out:
        run["output_dir"] = args.out
    if args.name:
        run["name"] = args.name
    if args.dry_run:
        run["dry_run"] = True
    if args.speed_scale is not None:
        run["speed_scale"] = args.speed_scale
    if args.rerun:
        run["rerun"] = True
    if args.no_record:
        run["record"] = False
    if args.tree is not None:
        sim["tree"] = args.tree
    if args.seed is not None:
        sim["seed"] = args.seed
        run["seed"] = args.seed
    out = {}
    if run:
        out["run"] = run
    if sim:
        out["sim"] = sim
    return out


def run(args: argparse.Namespace) -> int:
    cfg = config_from_args(args, flag_overrides(args))
    run_dir = create_run_dir(cfg.run.output_dir, cfg.run.name)
    (run_dir / "config.toml").write_text(cfg.to_toml())
    write_status(run_dir, state="not-run", reason="the inspection loop is not built yet")
    print(f"run directory: {run_dir}")
    print("wrote the resolved config; the inspection loop itself is not built yet, so nothing moved or was captured")
    return 0
