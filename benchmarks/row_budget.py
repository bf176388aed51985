"""A SIMULATED row with a per-tree budget and the information stop vs the same row at a fixed view count
(issue 35: >= 60 trees per hour at the per-tree F1 of a 30-view run), paired on the same trees and seeds.

``python -m benchmarks row_budget [--trees 5] [--fixed 30] [--views 30] [--stop-gain 0.35] [--patience 2]
[--time-budget 0] [--width 320 --height 240] [--planner semantic] [--drift 0.05] [--seed 0] [--out DIR]``

With --out, rerunning the same command keeps a completed visit and resumes one that ended early (a fault on a
busy machine, a kill) at its tree and view; a resumed tree is not exactly the tree run uninterrupted (the
planner's random state starts again), which the table then says ("resumed").

Two visits of the default SIMULATED row (blightscout/row.py, benchmark trees 1-5 then random trees, the
SIMULATED Husky with --drift odometry scale error, the SIMULATED arm), identical but for the per-tree budget:

1. fixed: every tree gets exactly --fixed views (no early stop);
2. budget: at most --views views and --time-budget s of arm time per tree, and the information stop ([run]
   stop_gain_ratio = --stop-gain, stop_patience = --patience; pipeline/planning/early_stop.py).

Same plan, same run seed, same odometry drift and marker noise: tree by tree the two runs see the same tree from
the same stop until the budgeted one stops, so the per-tree F1 difference is the price of the stop. F1 is the
row map's strict per-tree F1 (trees.csv f1, pipeline/row/rowmap.py score_tree).

Robot time per tree (trees.csv robot_s) = arm motion (stow + the views' planned trajectories at the xArm's
limits) + base motion (the SIMULATED Husky's drive) + compute (localization and every compute phase of the
tree's inspection measured on this machine, capture included: on the simulation that is the renderer's CPU
time, which a real camera does not spend: printed apart as "capture s"). Trees per hour = 3600 x trees / the
sum. The machine and its load are printed with the table: compute dominates on a loaded 2-core VM.
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import tempfile
import time
from pathlib import Path

from benchmarks.common import print_table


def _cfg(args, views: int, run_extra: dict):
    from blightscout.config import load_config

    run = {"viewpoints": views, "record": False, "planner": args.planner, "seed": args.seed, **run_extra}
    return load_config(None, {"run": run, "sim": {"width": args.width, "height": args.height},
                              "drivers": {"arm": "simulated"},
                              "mobile_base": {"kind": "fake", "odom_timeout_s": 3.0, "estop_timeout_s": 3.0,
                                              "fake": {"odom_scale_error": args.drift, "seed": args.seed}}})


def _visit(args, out: Path, name: str, views: int, run_extra: dict) -> tuple[Path, str, float]:
    """One visit into out/name; with --out, a visit already completed there is kept and one that ended early
    (a fault, a kill) is resumed at its tree and view (blightscout/row.py), so a long benchmark survives a busy
    machine. (state, wall seconds of this call)."""
    from blightscout.row import RowRun, default_plan
    from blightscout.rundir import read_status

    d = out / name
    state = read_status(d).get("state") if (d / "run.json").exists() else None
    if state == "completed":
        print(f"{name}: kept the completed visit in {d}")
        return d, state, 0.0
    d.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    res = RowRun(_cfg(args, views, run_extra), d, default_plan(args.trees, args.seed), views,
                 resume=state is not None, progress=True, seed=args.seed).run()
    return d, res.state, time.monotonic() - t0


def _trees(d: Path) -> dict[str, dict]:
    rows = {r["tree_id"]: r for r in csv.DictReader((d / "trees.csv").open())}
    for line in (d / "row.jsonl").read_text().splitlines():   # the journal keeps every phase's seconds
        rec = json.loads(line)
        if rec.get("event") == "tree" and rec["tree_id"] in rows:
            rows[rec["tree_id"]]["_seconds"] = rec.get("seconds") or {}
    return rows


def _resumed(d: Path, tid: str) -> bool:
    """Whether tree `tid`'s inspection in visit `d` ran in more than one segment (resumed after a stop)."""
    from blightscout.rundir import read_status

    f = d / "trees" / tid
    return (f / "run.json").exists() and len(read_status(f).get("segments") or []) > 1


def _split(r: dict) -> tuple[float, float, float, float]:
    """(arm motion, base motion, compute, of which capture) s of one trees.csv row."""
    f = lambda k: float(r[k]) if r.get(k) else 0.0   # noqa: E731
    capture = float(r.get("_seconds", {}).get("capture_s", 0.0))
    return f("stow_s") + f("arm_motion_s"), f("drive_s"), f("localize_s") + f("compute_s"), capture


def main(argv: list[str]) -> None:
    ap = argparse.ArgumentParser(prog="python -m benchmarks row_budget", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--trees", type=int, default=5)
    ap.add_argument("--fixed", type=int, default=30, help="views per tree of the fixed run (default 30)")
    ap.add_argument("--views", type=int, default=30, help="view budget per tree of the budgeted run (default 30)")
    ap.add_argument("--stop-gain", type=float, default=0.35, help="[run] stop_gain_ratio (default 0.35)")
    ap.add_argument("--patience", type=int, default=2, help="[run] stop_patience (default 2)")
    ap.add_argument("--time-budget", type=float, default=0.0, help="[run] time_budget_s (default 0 = none)")
    ap.add_argument("--planner", default="semantic")
    ap.add_argument("--width", type=int, default=320)
    ap.add_argument("--height", type=int, default=240)
    ap.add_argument("--drift", type=float, default=0.05, help="odometry scale error (default 5 %%)")
    ap.add_argument("--seed", type=int, default=0,
                    help="the row's seed: its spacing, random trees past the fifth, marker and odometry noise, and "
                         "the run's seeds (default 0)")
    ap.add_argument("--out", help="keep the runs here (default: a temporary directory)")
    args = ap.parse_args(argv)

    tmp = None
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
    else:
        tmp = tempfile.TemporaryDirectory(prefix="bench-row-budget-")
        out = Path(tmp.name)
    budget = {"stop_gain_ratio": args.stop_gain, "stop_patience": args.patience, "time_budget_s": args.time_budget}
    load0 = os.getloadavg()[0]
    d_fixed, st_fixed, wall_fixed = _visit(args, out, "fixed", args.fixed, {})
    d_stop, st_stop, wall_stop = _visit(args, out, "budget", args.views, budget)
    if "completed" not in (st_fixed, st_stop) or st_fixed != st_stop:
        print(f"visits ended {st_fixed!r} (fixed) and {st_stop!r} (budget): rerun with the same --out to resume them")
    load1 = os.getloadavg()[0]
    fixed, stop = _trees(d_fixed), _trees(d_stop)

    rows, diffs, sums = [], [], {"fixed": [0.0] * 5, "budget": [0.0] * 5}
    for tid, a in fixed.items():
        b = stop[tid]
        fa, fb = (float(a["f1"]) if a["f1"] else None), (float(b["f1"]) if b["f1"] else None)
        if fa is not None and fb is not None:
            diffs.append(fb - fa)
        for key, r in (("fixed", a), ("budget", b)):
            arm, base, comp, cap = _split(r)
            for i, v in enumerate((float(r["robot_s"] or 0.0), arm, base, comp, cap)):
                sums[key][i] += v
        sa, sb = _split(a), _split(b)
        again = [k for k, dd in (("fixed", d_fixed), ("budget", d_stop)) if _resumed(dd, tid)]
        rows.append([tid + (f" (resumed: {', '.join(again)})" if again else ""), a["sim"], a["views"], b["views"], a["stopped_by"], b["stopped_by"], "" if fa is None else f"{fa:.3f}",
                     "" if fb is None else f"{fb:.3f}", "" if fa is None or fb is None else f"{fb - fa:+.3f}",
                     a["robot_s"], b["robot_s"], f"{sa[0]:.1f}/{sa[1]:.1f}/{sa[2]:.1f}",
                     f"{sb[0]:.1f}/{sb[1]:.1f}/{sb[2]:.1f}", f"{sa[3]:.1f}", f"{sb[3]:.1f}"])
    print(f"load average {load0:.1f} at the start, {load1:.1f} at the end")
    stop_words = f"information stop {args.stop_gain:g} x peak gain for {args.patience} steps" + (
        f", time budget {args.time_budget:g} s" if args.time_budget else "")
    print_table(f"SIMULATED row (seed {args.seed}), {args.trees} trees, {args.planner} planner, "
                f"{args.width}x{args.height}, drift "
                f"{args.drift * 100:.0f} %: {args.fixed} fixed views vs at most {args.views} views with the "
                f"{stop_words}",
                ["tree", "sim", "views fixed", "views budget", "stopped fixed", "stopped budget", "F1 fixed", "F1 budget", "dF1",
                 "robot s fixed", "robot s budget", "arm/base/compute fixed", "arm/base/compute budget",
                 "capture s fixed", "capture s budget"], rows)

    done = {key: sum(1 for r in rs.values() if r["state"] in ("completed", "stopped") and r["robot_s"])
            for key, rs in (("fixed", fixed), ("budget", stop))}

    def tph(key: str, minus_capture: bool = False) -> str:
        total = sums[key][0] - (sums[key][4] if minus_capture else 0.0)
        return f"{3600.0 * done[key] / total:.0f}" if total > 0 else "n/a"

    paired = [(float(a["f1"]), float(stop[t]["f1"])) for t, a in fixed.items() if a["f1"] and stop[t]["f1"]]
    print()
    print(f"trees per hour {tph('budget')} with the budget vs {tph('fixed')} at {args.fixed} fixed views "
          f"(without the SIMULATED renderer's capture time: {tph('budget', True)} vs {tph('fixed', True)})")
    print(f"views per tree {sum(int(r['views']) for r in stop.values()) / max(1, done['budget']):.1f} with the "
          f"budget vs {sum(int(r['views']) for r in fixed.values()) / max(1, done['fixed']):.1f}")
    for key in ("fixed", "budget"):
        s, m = sums[key], max(1, done[key])
        print(f"robot time per tree, {key} ({done[key]} trees): {s[0] / m:.1f} s = arm motion {s[1] / m:.1f} + base "
              f"motion {s[2] / m:.1f} + compute {s[3] / m:.1f} (of which SIMULATED capture {s[4] / m:.1f})")
    if diffs:
        print(f"per-tree F1 mean {sum(b for _, b in paired) / len(paired):.3f} with the budget vs "
              f"{sum(a for a, _ in paired) / len(paired):.3f} at {args.fixed} views ({len(paired)} paired trees); "
              f"worst per-tree F1 change {min(diffs):+.3f}, trees within 0.03: {sum(d >= -0.03 for d in diffs)}/"
              f"{len(diffs)}")
    print(f"wall time: fixed {wall_fixed:.0f} s, budget {wall_stop:.0f} s; runs in {out}"
          + (" (deleted)" if tmp else ""))
    if tmp is not None:
        tmp.cleanup()


if __name__ == "__main__":
    import sys

    main(sys.argv[1:])
