"""The paper's experiment in one command: trees x planners x runs, then its table and its two figures.

Each run is a full simulated inspection (blightscout/experiment_worker.py) in its own spawned process (never
forked: Zenoh; `--backend ray`: a Ray task, blightscout/experiment_ray.py) on its own private bus,
writing `<out>/tree<T>/<planner>/run_<R>/`. A run whose directory already says it finished is not run again,
so an interrupted experiment resumes where it stopped.

Aggregation follows the paper: per viewpoint, the mean over classes of the per-class F1 (paper counting) and
the coverage (both metrics: ours, known voxel centres in the ROI, and the paper's, known voxels of the
key-inclusive box over volume / res^3, see pipeline/evaluation/metrics_csv.py); per tree the mean and standard deviation over its runs; then the mean of those over trees.
A run that ended before the budget (the planner's stop rule) keeps its last values for the later viewpoints.
The report (`report`, blightscout/experiment_report.py) writes that table and beside it over all runs mean
± std and a 95 % t-interval, each planner paired per (tree, seed) with a reference, per tree, experiment_summary.json and the
figures. `report` reads only the directory, so `experiment --report-only` redoes it without running anything;
a run without a complete metrics.csv gets one line naming its directory and the others are reported.
"""
from __future__ import annotations

import csv
import json
import multiprocessing
import os
import re
import tomllib
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from blightscout.experiment_spec import RunSpec, row_args  # noqa: F401  (row_args: the workers' import)
from blightscout.experiment_worker import run_one


def _finished(run_dir: Path) -> bool:
    f = run_dir / "run.json"
    if not f.exists():
        return False
    try:
        return json.loads(f.read_text()).get("state") in ("completed", "stopped")
    except json.JSONDecodeError:
        return False


def run_experiment(specs: list[Any], out: Path, views: int, config_path: str | None, jobs: int,
                   extra_overrides: dict | None = None, progress: Callable[[int, int, RunSpec, str], None] | None = None,
                   backend: str = "process", address: str | None = None) -> list[tuple[RunSpec, str]]:
    """Run every spec not yet finished; returns (spec, state) for each. A spec is a RunSpec (one tree) or a
    blightscout/experiment_rows.py RowSpec (a whole SIMULATED row, `views` views per tree).

    backend: "process" (`jobs` spawned processes on this host) or "ray" (Ray tasks, blightscout/experiment_ray.py:
    a local Ray with `jobs` CPUs, or the cluster at `address`). Either way each run is isolated: its own private
    bus (hub port 0: the kernel picks a free port at bind, bus.rendezvous) and its own directory."""
    if backend not in ("process", "ray"):
        raise ValueError(f"backend: must be 'process' or 'ray', got {backend!r}")
    out.mkdir(parents=True, exist_ok=True)
    todo = [s for s in specs if not _finished(s.directory(out))]
    done = [(s, "completed (earlier)") for s in specs if s not in todo]
    results: list[tuple[RunSpec, str]] = list(done)
    if progress:
        for s, st in done:
            progress(len(results), len(specs), s, st)
    prepared = []
    for s in todo:
        d = s.directory(out)
        if d.exists():  # an interrupted run: start it again from scratch
            for f in sorted(d.rglob("*"), reverse=True):
                f.unlink() if f.is_file() else f.rmdir()
        d.mkdir(parents=True, exist_ok=True)
        if hasattr(s, "trees"):     # a row run (blightscout/experiment_rows.py RowSpec)
            from blightscout.experiment_rows import row_overrides

            prepared.append((s, row_overrides(s, views, d.name, extra_overrides), d))
        else:
            prepared.append((s, run_overrides(s, views, d.name, extra_overrides), d))
    if backend == "ray":
        from blightscout.experiment_ray import run_on_ray

        finished = run_on_ray(prepared, config_path, jobs, address)
    else:
        finished = _run_on_pool(prepared, config_path, jobs)
    for s, state in finished:
        results.append((s, state))
        if progress:
            progress(len(results), len(specs), s, state)
    return results


def run_overrides(spec: RunSpec, views: int, name: str, extra_overrides: dict | None = None) -> dict:
    """The config overrides of one run: its planner, tree, seed and budget, the simulated arm, no recording,
    a private bus; then the experiment's own `--set` overrides on top."""
    ov = {"run": {"planner": spec.planner, "viewpoints": views, "seed": spec.seed, "name": name, "record": False},
          "sim": {"tree": spec.tree, "seed": spec.seed},
          "drivers": {"arm": "simulated"},
          "bus": {"hub": "tcp/127.0.0.1:0"}}
    if extra_overrides:
        from blightscout.config_loader import merge
        ov = merge(ov, extra_overrides)
    return ov


def _run_on_pool(prepared: list[tuple[RunSpec, dict, Path]], config_path: str | None, jobs: int
                 ) -> Iterator[tuple[RunSpec, str]]:
    """The process backend: each run in its own spawned process (never forked: Zenoh), in submission order."""
    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(processes=max(1, jobs), maxtasksperchild=1) as pool:
        pending = [(s, pool.apply_async(run_one, (config_path, ov, str(d), row_args(s)))) for s, ov, d in prepared]
        for s, r in pending:
            try:
                state = r.get()
            except Exception as e:  # noqa: BLE001 - one failed run must not lose the others
                state = f"failed: {type(e).__name__}: {e}"
            yield s, state


def read_run_curves(run_dir: Path, views: int, coverage_column: str = "Coverage_Percent"
                    ) -> tuple[np.ndarray, np.ndarray] | None:
    """(mean F1 per viewpoint, coverage % per viewpoint), length `views`, from a run's metrics.csv.

    coverage_column: "Coverage_Percent" (ours) or "Coverage_Paper_Percent" (the paper's metric; NaN where a
    file lacks it)."""
    f = run_dir / "metrics.csv"
    if not f.exists():
        return None
    f1: dict[int, list[float]] = {}
    cov: dict[int, float] = {}
    with open(f) as fh:
        for row in csv.DictReader(fh):
            k = int(row["Viewpoint"])
            cell = row.get(coverage_column) or ""
            cov[k] = float(cell) if cell != "" else np.nan
            if row["F1_Score"] != "":
                f1.setdefault(k, []).append(float(row["F1_Score"]))
    if not cov:
        return None
    F = np.full(views, np.nan)
    C = np.full(views, np.nan)
    for k in range(views):
        if k in cov:
            C[k] = cov[k]
            F[k] = np.mean(f1[k]) if k in f1 else 0.0
        elif k > 0:  # ended early: carry the last values forward
            C[k], F[k] = C[k - 1], F[k - 1]
    return F, C


@dataclass
class Aggregate:
    """One planner's curves over viewpoints (index 0 = the first observation).

    The paper's aggregation (its table): per tree the mean and population std over that tree's runs, then the
    mean of those over trees (f1_curve/f1_std, cov_*, cov_paper_*). The runs themselves, for the statistics
    over all runs and the pairing per (tree, seed) (blightscout/experiment_report.py): run_keys[i] = (tree,
    seed) of row i of run_f1 / run_cov / run_cov_paper (shape runs x views; the paper's coverage is NaN for a
    file without its column)."""

    planner: str
    f1_curve: np.ndarray      # mean over trees of per-tree mean, per viewpoint
    f1_std: np.ndarray        # mean over trees of per-tree std
    cov_curve: np.ndarray
    cov_std: np.ndarray
    runs: int
    cov_paper_curve: np.ndarray | None = None  # the paper's coverage metric (metrics.csv Coverage_Paper_Percent)
    cov_paper_std: np.ndarray | None = None
    run_keys: list[tuple[int, int]] = field(default_factory=list)
    run_f1: np.ndarray | None = None
    run_cov: np.ndarray | None = None
    run_cov_paper: np.ndarray | None = None


def aggregate(out: Path, specs: list[RunSpec], views: int) -> dict[str, Aggregate]:
    """Per planner, the curves of the specs' runs that have a metrics.csv (see Aggregate)."""
    by_planner: dict[str, dict[int, list[tuple[np.ndarray, np.ndarray, np.ndarray]]]] = {}
    keys: dict[str, dict[int, list[tuple[int, int]]]] = {}
    for s in specs:
        curves = read_run_curves(s.directory(out), views)
        if curves is not None:
            paper = read_run_curves(s.directory(out), views, "Coverage_Paper_Percent")
            by_planner.setdefault(s.planner, {}).setdefault(s.tree, []).append((*curves, paper[1]))
            keys.setdefault(s.planner, {}).setdefault(s.tree, []).append((s.tree, s.seed))
    result = {}
    for planner, trees in by_planner.items():
        fm, fs, cm, cs, pm, ps = [], [], [], [], [], []
        n = 0
        for runs in trees.values():
            F = np.stack([r[0] for r in runs])
            C = np.stack([r[1] for r in runs])
            P = np.stack([r[2] for r in runs])
            fm.append(np.nanmean(F, 0))
            fs.append(np.nanstd(F, 0))
            cm.append(np.nanmean(C, 0))
            cs.append(np.nanstd(C, 0))
            with np.errstate(all="ignore"):  # runs written before the paper's column: NaN, no warning
                pm.append(np.nanmean(P, 0) if np.isfinite(P).any() else np.full(views, np.nan))
                ps.append(np.nanstd(P, 0) if np.isfinite(P).any() else np.full(views, np.nan))
            n += len(runs)
        every = [r for runs in trees.values() for r in runs]
        result[planner] = Aggregate(planner, np.mean(fm, 0), np.mean(fs, 0), np.mean(cm, 0), np.mean(cs, 0), n,
                                    np.mean(pm, 0), np.mean(ps, 0),
                                    run_keys=[k for ks in keys[planner].values() for k in ks],
                                    run_f1=np.stack([r[0] for r in every]), run_cov=np.stack([r[1] for r in every]),
                                    run_cov_paper=np.stack([r[2] for r in every]))
    return result


def run_detectors(out: Path, specs: list[RunSpec]) -> list[str]:
    """The detectors the runs' run.json name (sorted, unique); runs without one are left out."""
    found = set()
    for s in specs:
        f = s.directory(out) / "run.json"
        try:
            d = json.loads(f.read_text()).get("detector") if f.exists() else None
        except json.JSONDecodeError:
            d = None
        if d:
            found.add(str(d))
    return sorted(found)


def discover_runs(out: Path) -> list[RunSpec]:
    """The run directories of an experiment directory, <out>/tree<T>/<planner>/run_<R>/, as RunSpecs; the seed
    is the run's own (its config.toml [run] seed), else the run number (the experiment's rule)."""
    specs = []
    for d in sorted(out.glob("tree*/*/run_*")):
        mt, mr = re.fullmatch(r"tree(\d+)", d.parent.parent.name), re.fullmatch(r"run_(\d+)", d.name)
        if not (d.is_dir() and mt and mr):
            continue
        seed = int(mr.group(1))
        try:
            seed = int(tomllib.loads((d / "config.toml").read_text())["run"]["seed"])
        except (OSError, KeyError, TypeError, ValueError, tomllib.TOMLDecodeError):
            pass
        specs.append(RunSpec(int(mt.group(1)), d.parent.name, int(mr.group(1)), seed))
    return specs


def runs_budget(out: Path, specs: list[RunSpec]) -> int | None:
    """The viewpoint budget most of the runs' run.json name (the larger on a tie); None if none says."""
    budgets = Counter()
    for s in specs:
        try:
            v = json.loads((s.directory(out) / "run.json").read_text()).get("viewpoints")
        except (OSError, json.JSONDecodeError):
            continue
        if isinstance(v, int) and v > 0:
            budgets[v] += 1
    return max(budgets, key=lambda v: (budgets[v], v)) if budgets else None


def check_run(run_dir: Path, views: int) -> str | None:
    """Why a run cannot be counted at `views` viewpoints, or None: no metrics.csv, a row that does not parse (a
    run killed while writing it), or fewer viewpoints than the budget while run.json does not say the run
    finished (a planner that stopped early has finished: its last values are carried forward)."""
    f = run_dir / "metrics.csv"
    if not f.exists():
        return "no metrics.csv"
    last = -1
    try:
        with open(f, newline="") as fh:
            reader = csv.DictReader(fh)
            for row in reader:
                if None in row.values() or None in row:   # a short row (killed mid-write) or a long one
                    given = sum(v is not None for k, v in row.items() if k is not None)
                    return (f"metrics.csv truncated: line {reader.line_num} has {given} of "
                            f"{len(reader.fieldnames)} fields")
                float(row["Coverage_Percent"])
                if row["F1_Score"] != "":
                    float(row["F1_Score"])
                last = max(last, int(row["Viewpoint"]))
    except (KeyError, ValueError, csv.Error) as e:
        return f"metrics.csv unreadable: {type(e).__name__}: {e}"
    if last < 0:
        return "metrics.csv has no viewpoint"
    if last + 1 < views and not _finished(run_dir):
        try:
            state = json.loads((run_dir / "run.json").read_text()).get("state")
        except (OSError, json.JSONDecodeError):
            state = None
        says = f"run.json says {state!r}" if state else "no readable run.json"
        return f"metrics.csv truncated: {last + 1} of {views} viewpoints and {says}"
    return None


def default_jobs() -> int:
    return max(1, (os.cpu_count() or 2))
