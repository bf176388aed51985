"""A row run's outputs, from its journal (row.jsonl) and its trees' own run directories (trees/<id>/):

- ``symptoms.csv`` / ``symptoms.json``: the row map (pipeline/row/rowmap.py), one row per symptom, row frame
  (m): tree_id, position along the row, height, side (row side / far side, seen from the lane), bearing
  around the trunk, distance from the trunk, class, confidence, views, which stops saw it, how its tree was
  decided (assigned_by: "wood" along its branch, or "nearest trunk"; ambiguous_with: the other trees it may be
  on where the wood cannot tell, pipeline/row/wood.py), its position's 1-sigma per axis;
- ``trees.csv``: one row per tree: symptoms by class, views and why its inspection ended (stopped_by:
  view_budget, time_budget, information, planner, ... pipeline/planning/early_stop.py STOPPED_BY; stop_reason in
  words), seconds (stow, drive, localize, arm motion, compute, robot time), odometry and (SIMULATED)
  re-localization error, SIMULATED F1 of the row map, its symptoms of other trees (and how many of them the
  assignment flagged ambiguous with the right tree), markers counted twice across stops and split within one
  tree map;
- ``clusters.csv``: the same row map built from the trees' paper voxel clusters (their symptoms.csv) instead of
  their symptom instances (instances.csv, one per symptom: what symptoms.csv, the report, the comparison of
  visits and the row's F1 use), kept beside for reproducibility of the paper's counting; trees.csv's
  `f1_clusters` is its SIMULATED per-tree F1;
- ``changes.csv`` (with an earlier visit): pipeline/row/compare.py;
- ``report.html``: pipeline/row/report.py.

Each file appears complete or not at all (written to a staging directory, then renamed).
"""
from __future__ import annotations

import csv
import json
import math
import shutil
from pathlib import Path

import numpy as np

from pipeline.row.compare import compare_visits, read_row_symptoms, write_changes
from pipeline.row.frame import Pose2
from pipeline.row.rowmap import (CLASS_NAMES, RowMarker, RowSymptom, assign_to_trees, label_with_gt,
                                 merge_across_stops, read_tree_run, score_tree)
from pipeline.row.stops import RowPlan

SYMPTOM_COLUMNS = ["tree_id", "number", "class_name", "along_row_m", "height_m", "side", "bearing_deg",
                   "distance_from_trunk_m", "x_m", "y_m", "z_m", "mean_confidence", "views", "stop", "number_in_tree",
                   "seen_from", "gt_marker", "class_id", "simulated", "assigned_by", "sigma_x_m", "sigma_y_m",
                   "sigma_z_m", "source", "ambiguous_with"]
TREE_COLUMNS = ["tree_id", "x_m", "sim", "state", "views", "stopped_by", "stop_reason", "symptoms", "shepherds_crooks",
                "cankers", "leader_cankers", "robot_s", "stow_s", "drive_s", "localize_s", "arm_motion_s", "compute_s",
                "hidden_s", "wall_s", "outputs_wall_s", "odom_error_m", "relocalization_error_m", "f1", "f1_crook", "f1_canker", "wrong_tree",
                "double_counted", "double_in_tree_map", "tree_map_f1", "f1_clusters", "report", "wrong_tree_flagged"]
LEADER_RADIUS_M = 0.06   # a symptom this close to the trunk's axis is "on the leader"


def _staged(row_dir: Path) -> Path:
    d = row_dir / ".row-outputs.tmp"
    if d.exists():
        shutil.rmtree(d)
    d.mkdir()
    return d


def tree_location(s: RowSymptom, trunk_xy: tuple[float, float], side: str) -> dict:
    """Where on its tree a symptom is, for the grower: height (m), distance from the trunk's axis (m), the
    side of the tree ("row side" = toward the lane the robot drives in, "far side") and the bearing around
    the trunk (deg, 0 = toward the lane, 90 = ahead along the row, seen from above)."""
    dx, dy = s.position_m[0] - trunk_xy[0], s.position_m[1] - trunk_xy[1]
    lane = 1.0 if side == "right" else -1.0        # the lane is at +y for trees on the robot's right
    bearing = math.degrees(math.atan2(dx, lane * dy)) % 360.0
    return {"height_m": s.position_m[2], "distance_m": math.hypot(dx, dy),
            "side": "row side" if lane * dy >= 0 else "far side", "bearing_deg": bearing}


def build_row_map(row_dir: Path, plan: RowPlan, records: list[dict], markers: list[RowMarker] | None,
                  radius_m: float, sources: tuple[str, ...] = ("instances",)) -> tuple[dict[str, list[RowSymptom]],
                                                                                    dict[str, dict]]:
    """The row map of the trees committed to `records` (row.jsonl), per source of the trees' symptoms
    ("instances": each tree map's symptom instances; "clusters": its paper voxel clusters;
    pipeline/row/rowmap.py read_tree_run), and, per tree id, its stop and tree records."""
    per: dict[str, dict] = {}
    for r in records:
        if r.get("event") in ("stop", "tree"):
            per.setdefault(r["tree_id"], {})[r["event"]] = r
            if r["event"] == "stop":
                per[r["tree_id"]].pop("tree", None)
    from pipeline.mapping.grid import SemanticOccupancyGrid
    from pipeline.row.wood import RowWood

    found: dict[str, list[RowSymptom]] = {src: [] for src in sources}
    wood = None
    for t in plan.trees:
        rec = per.get(t.tree_id, {})
        tree_dir = row_dir / "trees" / t.tree_id
        if rec.get("tree", {}).get("state") in ("completed", "stopped") and (tree_dir / "symptoms.csv").exists():
            pose = Pose2.from_list(rec["stop"]["localized_row"])
            for src in sources:
                found[src] += read_tree_run(tree_dir, t.tree_id, pose, src)
            map_path = tree_dir / "map.npz"
            if map_path.exists():
                grid = SemanticOccupancyGrid.load_npz(map_path)
                wood = wood or RowWood(resolution_m=float(grid.resolution_m))
                wood.add_map(grid, pose)
    trunks = {t.tree_id: t.trunk_row_xy for t in plan.trees}
    maps = {}
    for src in sources:
        row_map = assign_to_trees(merge_across_stops(found[src]), trunks, wood)
        maps[src] = label_with_gt(row_map, markers, radius_m) if markers else row_map
    return maps, per


def write_row_outputs(row_dir: Path, plan: RowPlan, records: list[dict], markers: list[RowMarker] | None,
                      compare: Path | None, simulated: bool, state: str, reason: str,
                      radius_m: float = 0.10) -> dict:
    """Write every output of the row (module docstring); returns a summary (trees done, symptoms, trees per
    hour, change counts)."""
    from pipeline.row.report import write_row_report

    row_dir = Path(row_dir)
    maps, per = build_row_map(row_dir, plan, records, markers, radius_m, ("instances", "clusters"))
    row_map, clusters = maps["instances"], maps["clusters"]
    trunks = {t.tree_id: t.trunk_row_xy for t in plan.trees}
    done_ids = [t.tree_id for t in plan.trees if per.get(t.tree_id, {}).get("tree", {}).get("state")
                in ("completed", "stopped")]
    numbered = _numbered(row_map, done_ids)
    out = _staged(row_dir)
    try:
        sim = "true" if simulated else "false"
        feats = []
        _write_symptoms_csv(out / "clusters.csv", _numbered(clusters, done_ids), trunks, plan.side, sim, "cluster")
        _write_symptoms_csv(out / "symptoms.csv", numbered, trunks, plan.side, sim, "instance")
        for tid, n, s in numbered:
            loc = tree_location(s, trunks[tid], plan.side)
            feats.append({"type": "Feature", "id": f"{tid}-{n}",
                          "geometry": {"type": "Point", "coordinates": [round(v, 4) for v in s.position_m]},
                          "properties": {"tree_id": tid, "number": n, "class_name": s.class_name,
                                         "class_id": s.class_id, "along_row_m": round(s.position_m[0], 3),
                                         "height_m": round(loc["height_m"], 3), "side": loc["side"],
                                         "bearing_deg": round(loc["bearing_deg"]), "views": s.views,
                                         "seen_from": list(s.seen_from), "assigned_by": s.assigned_by,
                                         "ambiguous_with": list(s.ambiguous_with),
                                         "sigma_m": [round(v, 4) for v in s.sigma_m],
                                         "simulated": simulated}})
        (out / "symptoms.json").write_text(json.dumps(
            {"type": "FeatureCollection", "frame_id": "row", "units": "m", "simulated": simulated,
             "row": {"name": plan.name, "side": plan.side,
                     "trunks": {t.tree_id: [t.x_m, 0.0] for t in plan.trees}},
             "features": feats}, indent=1))
        tree_rows = []
        robot_total, trees_timed = 0.0, 0
        for t in plan.trees:
            rec = per.get(t.tree_id, {})
            stop, tr = rec.get("stop") or {}, rec.get("tree") or {}
            mine = [s for s in row_map if s.tree_id == t.tree_id]
            sec = tr.get("seconds") or {}
            score = score_tree(t.tree_id, row_map, markers, radius_m) if markers and t.tree_id in done_ids else None
            score_c = score_tree(t.tree_id, clusters, markers, radius_m) if markers and t.tree_id in done_ids else None
            compute = sec.get("compute_s")
            if t.tree_id in done_ids and "robot_s" in sec:
                robot_total += sec["robot_s"]
                trees_timed += 1
            leader = sum(1 for s in mine if s.class_id == 1 and
                         tree_location(s, trunks[t.tree_id], plan.side)["distance_m"] <= LEADER_RADIUS_M)
            rep = f"trees/{t.tree_id}/report.html"
            row = {"tree_id": t.tree_id, "x_m": f"{t.x_m:.3f}", "sim": t.sim,
                   "state": tr.get("state") or ("at stop" if stop else "not reached"), "views": tr.get("views", 0),
                   "stopped_by": tr.get("stopped_by") or "", "stop_reason": tr.get("reason") or "",
                   "symptoms": len(mine), "shepherds_crooks": sum(s.class_id == 0 for s in mine),
                   "cankers": sum(s.class_id == 1 for s in mine), "leader_cankers": leader,
                   "robot_s": _f(sec.get("robot_s")), "stow_s": _f(sec.get("stow_s")), "drive_s": _f(sec.get("drive_s")),
                   "localize_s": _f(sec.get("localize_s")), "arm_motion_s": _f(sec.get("motion_s")),
                   "compute_s": _f(compute), "hidden_s": _f(sec.get("hidden_s")), "wall_s": _f(sec.get("wall_s")),
                   "outputs_wall_s": _f(sec.get("outputs_wall_s")),
                   "odom_error_m": _f(stop.get("odom_error_m"), 4),
                   "relocalization_error_m": _f(stop.get("relocalization_error_m"), 4),
                   "f1": "" if score is None else f"{score.mean_f1:.3f}",
                   "f1_crook": "" if score is None or 0 not in score.f1_by_class else f"{score.f1_by_class[0]:.3f}",
                   "f1_canker": "" if score is None or 1 not in score.f1_by_class else f"{score.f1_by_class[1]:.3f}",
                   "wrong_tree": "" if score is None else score.wrong_tree,
                   "wrong_tree_flagged": "" if score is None else score.wrong_tree_flagged,
                   "double_counted": "" if score is None else score.double_counted,
                   "double_in_tree_map": "" if score is None else score.double_in_tree_map,
                   "tree_map_f1": _f(tr.get("tree_map_f1"), 3),
                   "f1_clusters": "" if score_c is None else f"{score_c.mean_f1:.3f}",
                   "report": rep if (row_dir / rep).exists() else ""}
            tree_rows.append(row)
        with open(out / "trees.csv", "w", newline="") as f:
            w = csv.DictWriter(f, TREE_COLUMNS)
            w.writeheader()
            w.writerows(tree_rows)
        changes = None
        if compare is not None:
            earlier = read_row_symptoms(Path(compare) / "symptoms.csv")
            changes = compare_visits(earlier, row_map, radius_m)
            write_changes(changes, out / "changes.csv")
        tph = 3600.0 * trees_timed / robot_total if robot_total > 0 else None
        write_row_report(out / "report.html", plan, tree_rows, numbered, changes, simulated=simulated, state=state,
                         reason=reason, trees_per_hour=tph, compare=compare, markers=markers)
        for name in ("symptoms.json", "trees.csv", "changes.csv", "clusters.csv", "symptoms.csv", "report.html"):
            if (out / name).exists():
                (out / name).replace(row_dir / name)
    finally:
        shutil.rmtree(out, ignore_errors=True)
    counts = None
    if changes is not None:
        counts = {k: sum(1 for c in changes if c.status == k) for k in ("new", "gone", "persisting")}
    return {"trees_done": len(done_ids), "symptoms": len(numbered), "trees_per_hour": tph, "changes": counts}


def _numbered(row_map: list[RowSymptom], tree_ids: list[str]) -> list[tuple[str, int, RowSymptom]]:
    """(tree id, number within the tree from 1, symptom) in the order of `tree_ids` and of the row map."""
    out = []
    for tid in tree_ids:
        out += [(tid, i + 1, s) for i, s in enumerate(x for x in row_map if x.tree_id == tid)]
    return out


def _write_symptoms_csv(path: Path, numbered: list, trunks: dict, side: str, sim: str, source: str) -> None:
    """symptoms.csv's rows (SYMPTOM_COLUMNS; `source`: "instance" or "cluster", what number_in_tree numbers in
    the tree's own run: its instances.csv instance_id or its symptoms.csv number)."""
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(SYMPTOM_COLUMNS)
        for tid, n, s in numbered:
            loc = tree_location(s, trunks[tid], side)
            w.writerow([tid, n, s.class_name, f"{s.position_m[0]:.3f}", f"{loc['height_m']:.2f}", loc["side"],
                        f"{loc['bearing_deg']:.0f}", f"{loc['distance_m']:.2f}",
                        *(f"{v:.4f}" for v in s.position_m), f"{s.mean_confidence:.3f}", s.views, s.stop,
                        s.number, ";".join(s.seen_from), s.gt, s.class_id, sim, s.assigned_by,
                        *(f"{v:.4f}" for v in s.sigma_m), source, ";".join(s.ambiguous_with)])


def _f(v, digits: int = 2) -> str:
    return "" if v is None else f"{float(v):.{digits}f}"


__all__ = ["SYMPTOM_COLUMNS", "TREE_COLUMNS", "build_row_map", "tree_location", "write_row_outputs"]
