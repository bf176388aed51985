"""A SIMULATED row, end to end (issue 35): per-tree F1 in the row vs the same tree alone with a perfect base,
re-localization error under odometry drift, robot time per tree and trees per hour, double counting and wrong
trees, and revisit matching across two visits.

``python -m benchmarks row [--trees 5] [--views 6] [--width 320 --height 240] [--drift 0.05] [--no-alone]
[--out DIR] [--rescore DIR] [--reloc-errors 0 1 2 3 5] [--draws 20]``

1. visit 1: `blightscout row` (blightscout/row.py) on the default SIMULATED row (benchmark trees 1-5, then
   random trees; spacing 0.8-1.2 m, neighbours overlapping), the SIMULATED Husky with `--drift` odometry scale
   error, the SIMULATED arm (motion time = the planned trajectories' durations, Ruckig at the xArm's limits);
2. each tree alone: `blightscout inspect` of that simulated tree with a fixed, perfect base (the paper's set-up),
   same views, planner and seed; the per-tree F1 loss (alone - row) is paired: both runs scored against the
   tree's own markers with the strict one-to-one matching within [evaluation] radius_m, and its 95 % interval
   a paired bootstrap over the tree's markers and false detections (pipeline/row/evaluation.py); the worst and
   the mean over the trees with their intervals (trees fixed);
3. visit 2: the same row again with another drift (`--drift2`) and marker-noise seed, compared with visit 1
   (pipeline/row/compare.py); revisit matching scored against the SIMULATED markers (each labelled symptom's
   new / gone / persisting status and partner; precision/recall per status), as run and with `--reloc-errors`
   cm of re-localization error per stop added to visit 2 (`--draws` draws each), the gate at the symptoms'
   own uncertainty and widened by the added error.

`--rescore DIR [DIR ...]` runs nothing: it rewrites the row outputs of the visits earlier `--out DIR` runs kept
with this checkout's row map and prints the tables again (trees per hour and wall time need the run itself);
with several directories (rows of other `--row-seed`s) the F1 loss is over all their trees ("T01@k": tree T01 of
the k-th directory), the tables show the first. `--no-revisit` skips visit 2.

Robot time per tree = stow + drive + localize + the inspection's phases (capture, perception, mapping,
evaluation, planning: measured compute on this machine; motion: planned arm time). Trees per hour =
3600 x trees / the sum. The machine is printed with the table: compute dominates on a loaded 2-core VM.
"""
from __future__ import annotations

import argparse
import csv
import json
import tempfile
import time
from pathlib import Path

from benchmarks.common import print_table


def _overlap(args) -> str:
    """--overlap, else the row's default (blightscout/row.py OVERLAP), for the visits and the trees alone."""
    from blightscout.row import OVERLAP

    return getattr(args, "overlap", None) or OVERLAP


def _cfg(args, **over):
    from blightscout.config import load_config
    from blightscout.config_loader import merge

    base = {"run": {"viewpoints": args.views, "record": False, "planner": args.planner,
                    "seed": getattr(args, "run_seed", 0), "overlap": _overlap(args)},
            "sim": {"width": args.width, "height": args.height},
            "drivers": {"arm": "simulated"},
            "mobile_base": {"kind": "fake", "odom_timeout_s": 3.0, "estop_timeout_s": 3.0,
                            "fake": {"odom_scale_error": args.drift}}}
    from blightscout.config import parse_override

    for text in getattr(args, "set", None) or []:
        base = merge(base, parse_override(text))
    return load_config(None, merge(base, over))


def _visit(args, out: Path, name: str, seed: int, drift: float, compare: Path | None):
    from blightscout.row import RowRun, default_plan

    cfg = _cfg(args, mobile_base={"fake": {"odom_scale_error": drift, "seed": seed}})
    plan = default_plan(args.trees, args.row_seed)
    d = out / name
    d.mkdir(parents=True)
    t0 = time.monotonic()
    run = RowRun(cfg, d, plan, args.views, compare=compare, progress=True, seed=seed,
                 gain_region=getattr(args, "gain_region", None), tree_stop=getattr(args, "tree_stop", None),
                 outputs_behind=not getattr(args, "outputs_now", False))
    res = run.run()
    return d, res, run, time.monotonic() - t0


def wall_trees_per_hour(records: list[dict]) -> tuple[float, float | None] | None:
    """Trees per hour of wall-clock time of a row run in one segment, from its row journal (record times, s; a
    robot's wall clock only where the SIMULATED arm plays its trajectories in real time, [sim] time_scale 1):
    (trees committed x 3600 / (last tree commit - the segment's start, where the first tree's stop begins),
    (trees - 1) x 3600 / (last commit - first commit): the steady state, without the first tree's start and
    with every tree's outputs, hidden or not, in it; None with fewer than 2 trees). None for a resumed row."""
    segments = [r for r in records if r.get("event") == "segment"]
    commits = [float(r["time"]) for r in records if r.get("event") == "tree" and r.get("state") in
               ("completed", "stopped")]
    if len(segments) != 1 or not commits:
        return None
    first = 3600.0 * len(commits) / max(commits[-1] - float(segments[0]["time"]), 1e-9)
    steady = None if len(commits) < 2 else 3600.0 * (len(commits) - 1) / max(commits[-1] - commits[0], 1e-9)
    return first, steady


def _alone_scene(tree, k: int, run):
    """The scene of tree k alone: the very SimTree of the row (run.sim_row: headed back from its neighbours'
    trunks, mocks/sim/row.py row_trees) in the footprint frame of its ideal stop, its box, and its symptoms
    as ground truth (those on wood cut for a neighbour are gone from both sides)."""
    import numpy as np

    from blightscout.app import Scene

    t = run.sim_row.trees[k].tree
    n = len(t.pruned)
    cuts = f", {n} cut{'s' if n > 1 else ''} for its neighbours' trunks" if n else ""
    return Scene(np.asarray(t.roi_min, float), np.asarray(t.roi_max, float), t.ground_truth, t,
                 f"SIMULATED {tree.sim.replace(':', ' ')} as it stands in the row{cuts}")


def _alone(args, out: Path, tree, k: int, run) -> Path | None:
    """The tree inspected alone with a perfect base (same views, planner, seed; the tree of the row,
    `_alone_scene`); its run directory."""
    from blightscout.app import run_inspection

    kind, _, arg = tree.sim.partition(":")
    sim = {"tree": int(arg)} if kind == "benchmark" else {"tree": 0, "seed": int(arg)}
    cfg = _cfg(args, sim=sim, mobile_base={"kind": "none"}, run={"name": f"alone-{tree.tree_id}"})
    d = out / f"alone-{tree.tree_id}"
    d.mkdir(parents=True)
    res = run_inspection(cfg, d, progress=False, scene=_alone_scene(tree, k, run))
    return d if res.state in ("completed", "stopped") else None


def _markers(run) -> list:
    from pipeline.row.rowmap import RowMarker

    return [RowMarker(t.tree_id, int(m), int(c), tuple(float(v) for v in p))
            for t in run.sim_row.trees for m, c, p in t.markers_row]


def _loss(args, kept: list, source: str = "instances"):
    """The paired per-tree F1 loss (pipeline/row/evaluation.py) of visit 1 vs the trees alone, over every kept
    run directory (one row each; with several, a tree of run k is "T01@k"); both sides from the same `source`
    of the tree maps' symptoms: "instances" (the row's symptoms.csv, the alone run's instances.csv) or
    "clusters" (the paper's voxel clusters: the row's clusters.csv, the alone run's symptoms.csv)."""
    from pipeline.row.compare import read_row_symptoms
    from pipeline.row.evaluation import loss_summary, pooled_loss, tree_units
    from pipeline.row.rowmap import read_tree_run

    units = {}
    for j, (out, run) in enumerate(kept):
        markers = _markers(run)
        row = read_row_symptoms(out / "visit1" / ("symptoms.csv" if source == "instances" else "clusters.csv"))
        for k, t in enumerate(run.plan.trees):
            a = out / f"alone-{t.tree_id}"
            if not (a / "symptoms.csv").exists():
                continue
            alone = read_tree_run(a, t.tree_id, run.stop_of(k), source)
            key = t.tree_id if len(kept) == 1 else f"{t.tree_id}@{j}"
            units[key] = tree_units([s for s in row if s.tree_id == t.tree_id], alone,
                                    [m for m in markers if m.tree_id == t.tree_id], args.radius)
    if not units:
        return None
    return (loss_summary(units), pooled_loss(units)) if len(kept) > 1 else loss_summary(units)


def _revisit(args, d1: Path, d2: Path) -> list[list[str]]:
    """Revisit matching vs SIMULATED truth at several re-localization errors added to visit 2 (per stop,
    pipeline/row/evaluation.py perturb_stops), the gate at the symptoms' own uncertainty and widened to the
    added error."""
    import numpy as np

    from blightscout.row import RowJournal
    from pipeline.row.compare import compare_visits, read_row_symptoms
    from pipeline.row.evaluation import perturb_stops, score_changes
    from pipeline.row.rowmap import RELOCALIZATION_YAW_SIGMA_RAD

    s1, s2 = read_row_symptoms(d1 / "symptoms.csv"), read_row_symptoms(d2 / "symptoms.csv")
    stops = {r["tree_id"]: tuple(r["localized_row"][:2]) for r in RowJournal(d2).records() if r.get("event") == "stop"}
    rows = []
    for e_cm in args.reloc_errors:
        e = e_cm / 100.0
        for gate in ("own", "widened"):
            if e == 0 and gate == "widened":
                continue
            extra = 0.0 if gate == "own" else e / np.sqrt(2)
            draws = 1 if e == 0 else args.draws
            rng = np.random.default_rng(7)
            share, pr = [], {k: [[], []] for k in ("new", "gone", "persisting")}
            for _ in range(draws):
                now = s2 if e == 0 else perturb_stops(s2, stops, e, rng, RELOCALIZATION_YAW_SIGMA_RAD)
                sc = score_changes(compare_visits(s1, now, args.radius, extra_sigma_m=extra), s1, now)
                share.append(sc.share_correct)
                for k in pr:
                    pr[k][0].append(sc.precision(k))
                    pr[k][1].append(sc.recall(k))

            def m(v):
                v = [x for x in v if x is not None]
                return f"{np.mean(v):.2f}" if v else ""

            rows.append([f"{e_cm:g}", "symptoms' own" if gate == "own" else f"+{extra * 100:.1f} cm/axis",
                         str(draws), f"{100 * np.mean(share):.1f}", f"{100 * np.min(share):.1f}",
                         *(f"{m(pr[k][0])}/{m(pr[k][1])}" for k in ("persisting", "new", "gone"))])
    return rows, sc.labelled


def _rescore_outputs(run, d: Path, compare: Path | None, args) -> None:
    """Rewrite a kept visit's row outputs with this checkout's row map (its journal and trees are kept)."""
    from blightscout.row import RowJournal
    from pipeline.row.outputs import write_row_outputs

    write_row_outputs(d, run.plan, RowJournal(d).records(), _markers(run), compare, simulated=True,
                      state="completed", reason="rescored", radius_m=args.radius)


def main(argv: list[str]) -> None:
    ap = argparse.ArgumentParser(prog="python -m benchmarks row", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--trees", type=int, default=5)
    ap.add_argument("--views", type=int, default=6)
    ap.add_argument("--planner", default="semantic")
    ap.add_argument("--width", type=int, default=320)
    ap.add_argument("--height", type=int, default=240)
    ap.add_argument("--drift", type=float, default=0.05, help="odometry scale error of visit 1 (default 5 %%)")
    ap.add_argument("--drift2", type=float, default=0.03, help="odometry scale error of visit 2 (default 3 %%)")
    ap.add_argument("--no-alone", action="store_true", help="skip the trees alone (no F1 loss figure)")
    ap.add_argument("--out", help="keep the runs here (default: a temporary directory)")
    ap.add_argument("--rescore", metavar="OUT", nargs="+", help="do not run: score the runs earlier --out "
                    "directories kept (visit1, alone-*, visit2) with this checkout's row map, comparison and scoring; "
                    "the loss over all of them (the tables show the first)")
    ap.add_argument("--row-seed", type=int, default=0, help="seed of the SIMULATED row's spacing (default_plan) "
                    "and of the visits' noise (visit 1: 2 x seed, visit 2: 2 x seed + 1); default 0")
    ap.add_argument("--run-seed", type=int, default=0, help="[run] seed of the visits and of the trees alone "
                    "(planner and SIMULATED oracle detector noise): another draw of every tree, in the row and alone; "
                    "default 0")
    ap.add_argument("--gain-region", choices=("tree", "roi"), default=None,
                    help="where each tree's planner gains: its own part of its box, between the half-way planes "
                         "to the neighbours' trunks (tree, the default), or its whole box (roi, before session 4)")
    ap.add_argument("--tree-stop", choices=("paper", "budget"), default=None,
                    help="paper: a tree's inspection also ends by the paper's absolute gain threshold (before "
                         "session 4); budget: only by the view / time budget and the information stop (the default)")
    ap.add_argument("--overlap", choices=("serial", "one_view_behind"), default=None,
                    help="[run] overlap of every tree's inspection, in the row and alone (pipeline/overlap.py): "
                         "serial, or one_view_behind (the arm moves to the next view while this one is processed; "
                         "the row's default, blightscout/row.py OVERLAP)")
    ap.add_argument("--outputs-now", action="store_true",
                    help="write each tree's outputs before the row stows and drives on (before session 6), not "
                         "behind the next tree (blightscout/row.py OUTPUTS_BEHIND)")
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                    help="a config override of the visits and the trees alone, as `blightscout row --set` "
                         "(e.g. planning.gain.travel_top_k=8); repeatable")
    ap.add_argument("--no-revisit", action="store_true", help="skip visit 2 (no revisit table)")
    ap.add_argument("--reloc-errors", type=float, nargs="+", default=[0, 1, 2, 3, 5], metavar="CM",
                    help="re-localization errors (cm, rms in the plane, per stop) added to visit 2 for the "
                         "revisit-matching table (default: 0 1 2 3 5)")
    ap.add_argument("--draws", type=int, default=20, help="random draws per added error (default 20)")
    args = ap.parse_args(argv)
    from blightscout.config import load_config

    args.radius = load_config(None, {}).evaluation.radius_m

    tmp = None
    wall1 = wall2 = None
    r1 = None
    if args.rescore:
        from blightscout.row import RowRun, default_plan

        kept = []
        for o in args.rescore:
            o = Path(o)
            meta = json.loads((o / "bench.json").read_text()) if (o / "bench.json").exists() else {}
            args.row_seed = int(meta.get("row_seed", 0))
            run = RowRun(_cfg(args), o / "visit1", default_plan(args.trees, args.row_seed), args.views)
            run.build_sim_row()
            _rescore_outputs(run, o / "visit1", None, args)
            if (o / "visit2" / "row.jsonl").exists():
                _rescore_outputs(run, o / "visit2", o / "visit1", args)
            kept.append((o, run))
        out, run1 = kept[0]
        d1, d2 = out / "visit1", out / "visit2"
    else:
        if args.out:
            out = Path(args.out)
            out.mkdir(parents=True, exist_ok=True)
        else:
            tmp = tempfile.TemporaryDirectory(prefix="bench-row-")
            out = Path(tmp.name)
        (out / "bench.json").write_text(json.dumps({"row_seed": args.row_seed, "run_seed": args.run_seed,
                                                    "trees": args.trees, "views": args.views,
                                                    "gain_region": args.gain_region,
                                                    "tree_stop": args.tree_stop, "overlap": _overlap(args),
                                                    "outputs_now": args.outputs_now, "set": args.set}))
        d1, r1, run1, wall1 = _visit(args, out, "visit1", 2 * args.row_seed, args.drift, None)
        if not args.no_alone:
            for k, t in enumerate(run1.plan.trees):
                _alone(args, out, t, k, run1)
        d2 = None
        if not args.no_revisit:
            d2, r2, run2, wall2 = _visit(args, out, "visit2", 2 * args.row_seed + 1, args.drift2, d1)
        kept = [(out, run1)]
    trees = {r["tree_id"]: r for r in csv.DictReader((d1 / "trees.csv").open())}
    loss = None if args.no_alone else _loss(args, kept)
    loss_c = None if args.no_alone else _loss(args, kept, "clusters")
    pooled = pooled_c = None
    if isinstance(loss, tuple):
        (loss, pooled), (loss_c, pooled_c) = loss, loss_c

    rows = []
    for t in run1.plan.trees:
        r = trees[t.tree_id]
        lt = loss.per_tree.get(t.tree_id if len(kept) == 1 else f"{t.tree_id}@0") if loss else None
        rows.append([t.tree_id, t.sim, f"{t.x_m:.2f}", r["views"], "" if lt is None else f"{lt[0]:.3f}",
                     "" if lt is None else f"{lt[1]:.3f}",
                     "" if lt is None else f"{lt[2]:+.3f} [{lt[3][0]:+.2f}, {lt[3][1]:+.2f}]", r["wrong_tree"],
                     f"{r['double_counted']}/{r.get('double_in_tree_map', '')}", f"{float(r['odom_error_m']) * 100:.1f}",
                     f"{float(r['relocalization_error_m']) * 100:.2f}", r["robot_s"], r["arm_motion_s"],
                     r["drive_s"], r["compute_s"]])
    print_table(f"SIMULATED row: {args.trees} trees x {args.views} views, {args.planner} planner, "
                f"{args.width}x{args.height}, odometry drift {args.drift * 100:.0f} %, overlap {_overlap(args)}"
                + "".join(f", {t}" for t in args.set),
                ["tree", "sim", "x m", "views", "F1 row", "F1 alone", "loss [95 % CI]", "wrong tree", "double stops/map",
                 "odom err cm", "reloc err cm", "robot s", "arm s", "drive s", "compute s"], rows)
    rev = None
    if d2 is not None and (d2 / "changes.csv").exists():
        rev, labelled = _revisit(args, d1, d2)
        print()
    if rev:
        print_table(f"revisit matching vs SIMULATED truth ({labelled} labelled symptoms in the two visits; visit 2 "
                    f"with {args.drift2 * 100:.0f} % drift, its own re-localization plus the added error per stop)",
                    ["added reloc err cm", "gate", "draws", "status right %", "worst draw %", "persisting P/R",
                     "new P/R", "gone P/R"], rev)
    reloc = [float(r["relocalization_error_m"]) for r in trees.values() if r["relocalization_error_m"]]
    print()
    if r1 is not None:
        print(f"trees per hour {r1.trees_per_hour:.0f}" if r1.trees_per_hour else "trees per hour n/a")
        from blightscout.row import RowJournal

        sec = [r.get("seconds") or {} for r in RowJournal(d1).records() if r.get("event") == "tree"]
        hidden, robot = sum(x.get("hidden_s", 0.0) for x in sec), sum(x.get("robot_s", 0.0) for x in sec)
        if hidden and robot:
            print(f"  compute hidden behind the arm's motion {hidden / len(sec):.1f} s per tree (overlap "
                  f"{_overlap(args)}); with nothing hidden {3600 * len(sec) / (robot + hidden):.0f} trees per hour")
        wall = wall_trees_per_hour(RowJournal(d1).records())
        if wall is not None:
            out_s = [x["outputs_wall_s"] for x in sec if "outputs_wall_s" in x]
            instant = _cfg(args).sim.time_scale == 0
            print(f"trees per hour of wall time {wall[0]:.0f} (first tree's start to the last commit), "
                  + ("" if wall[1] is None else f"{wall[1]:.0f} from the first tree's commit to the last; ")
                  + f"outputs {'before the row drives on' if args.outputs_now else 'behind the next tree'}"
                  + ("" if not out_s else f", {sum(out_s) / len(out_s):.0f} s wall per tree")
                  + ("; the SIMULATED arm moved instantly ([sim] time_scale 0): a robot's wall clock with --set "
                     "sim.time_scale=1" if instant else f"; the SIMULATED arm at time_scale {_cfg(args).sim.time_scale:g}"))
    if loss:
        print(f"worst per-tree F1 loss vs the tree alone {loss.worst:+.3f} ({loss.worst_tree}; 95 % CI of the worst "
              f"[{loss.worst_ci[0]:+.3f}, {loss.worst_ci[1]:+.3f}]), mean {loss.mean:+.3f} "
              f"[{loss.mean_ci[0]:+.3f}, {loss.mean_ci[1]:+.3f}] (paired bootstrap over each tree's markers and "
              "false detections, trees fixed)")
        print(f"  the same with the paper's voxel clusters (row clusters.csv, alone symptoms.csv): worst "
              f"{loss_c.worst:+.3f} ({loss_c.worst_tree}; [{loss_c.worst_ci[0]:+.3f}, {loss_c.worst_ci[1]:+.3f}]), "
              f"mean {loss_c.mean:+.3f} [{loss_c.mean_ci[0]:+.3f}, {loss_c.mean_ci[1]:+.3f}]; per tree row/alone "
              + " ".join(f"{t} {v[0]:.2f}/{v[1]:.2f}" for t, v in loss_c.per_tree.items()))
        for name, pl in (("instances", pooled), ("the paper's voxel clusters", pooled_c)):
            if pl is not None:
                print(f"  pooled per tree over the {len(kept)} kept rows ({name}; each draw paired with its own tree "
                      f"alone): worst {pl.worst:+.3f} ({pl.worst_tree}; [{pl.worst_ci[0]:+.3f}, {pl.worst_ci[1]:+.3f}]), "
                      f"mean {pl.mean:+.3f} [{pl.mean_ci[0]:+.3f}, {pl.mean_ci[1]:+.3f}]; per tree "
                      + ", ".join(f"{t} {v[2]:+.3f} [{v[3][0]:+.2f}, {v[3][1]:+.2f}] (n {v[0]:.0f})"
                                  for t, v in pl.per_tree.items()))
    else:
        print("worst per-tree F1 loss vs the tree alone n/a (--no-alone)")
    print(f"re-localization error max {max(reloc) * 100:.2f} cm, mean {sum(reloc) / len(reloc) * 100:.2f} cm "
          f"(odometry scale error {args.drift * 100:.0f} %)" if reloc else "re-localization error n/a")
    print(f"symptoms assigned to the wrong tree {sum(int(r['wrong_tree'] or 0) for r in trees.values())} "
          f"({sum(int(r.get('wrong_tree_flagged') or 0) for r in trees.values())} of them flagged ambiguous with the "
          "right tree), "
          f"markers double counted across stops {sum(int(r['double_counted'] or 0) for r in trees.values())} "
          f"(and split within one tree's map {sum(int(r.get('double_in_tree_map') or 0) for r in trees.values())})")
    if len(kept) > 1:
        for j, (o, _) in enumerate(kept):
            for v in ("visit1", "visit2"):
                if (o / v / "trees.csv").exists():
                    tr = list(csv.DictReader((o / v / "trees.csv").open()))
                    tot = {k: sum(int(r.get(k) or 0) for r in tr) for k in ("wrong_tree", "double_counted",
                                                                              "double_in_tree_map", "wrong_tree_flagged")}
                    print(f"  row {j} ({o.name}) {v}: wrong tree {tot['wrong_tree']} ({tot['wrong_tree_flagged']} "
                          f"flagged ambiguous), double counted across stops "
                          f"{tot['double_counted']}, split within one tree's map {tot['double_in_tree_map']}")
    print(f"revisit matching correct {rev[0][3]} % (labelled symptoms whose new/gone/persisting status and "
          f"partner are right; visit 2 as run)" if rev else "revisit matching n/a (--no-revisit)")
    if wall1 is not None:
        print(f"wall time: visit 1 {wall1:.0f} s" + ("" if wall2 is None else f", visit 2 {wall2:.0f} s")
              + f"; runs in {out}")
    if tmp is not None:
        tmp.cleanup()


if __name__ == "__main__":
    import sys

    main(sys.argv[1:])
