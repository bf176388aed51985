"""One run of an experiment, as a worker runs it (a spawned process of the process backend, blightscout/
experiment.py, or a Ray task, blightscout/experiment_ray.py): the config with the run's overrides, one
inspection (or, for a row run, one SIMULATED row: blightscout/experiment_rows.py) into its directory, the state
it ended in. Both backends call this one function."""
from __future__ import annotations

from pathlib import Path


def run_one(config_path: str | None, overrides: dict, run_dir: str, row: dict | None = None) -> str:
    """One inspection into run_dir, or with `row` = {"trees": N, "seed": S} the default SIMULATED row of N
    trees of seed S (blightscout/row.py) with [run] viewpoints views per tree; returns its final state
    ("completed", "stopped", "failed", ...)."""
    # imported here, in the worker: the parent (and `experiment --report-only`) never loads the inspection
    from blightscout.config import load_config

    cfg = load_config(config_path, overrides)
    if row is not None:
        from blightscout.row import default_plan, run_row

        plan = default_plan(int(row["trees"]), int(row["seed"]))
        return run_row(cfg, Path(run_dir), plan, cfg.run.viewpoints, progress=False, seed=int(row["seed"])).state
    from blightscout.app import run_inspection

    result = run_inspection(cfg, Path(run_dir), progress=False)
    return result.state
