"""The grower's outputs of a run: detected symptoms (CSV, JSON), the overview pictures, plots, report.html.

Symptoms are the map's clusters (6-connected voxels of one symptom class) after the evaluation filters. Each
is numbered from the ground up (the number on the overview pictures and in the table) and located the way a
person walking up to the tree looks for it (pipeline/report/tree_location.py: height above the ground, side and
clock-face bearing around the trunk as seen from the row, distance from the trunk, which branch), as well as
in the robot's base-footprint frame (metres). When ground truth is known each symptom names the marker the
strict one-to-one matching paired it with, or why it has none (pipeline/report/facts.py: the match of each
detection, and every count the report shows). Every file says whether the run was simulated.

The page itself is in pipeline/report/html.py.
"""
from __future__ import annotations

import csv
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.mapping.config import CLASS_BACKGROUND, CLASS_CANKER, CLASS_SHEPHERDS_CROOK
from pipeline.report.facts import CLASS_NAMES, Match, class_name, match_detections
from pipeline.report.labels import place_labels
from pipeline.report.layout import fix_axes_box, tight_layout
from pipeline.report.tree_location import BranchTracer, TreeFrame, TreeLocation, locate

CLASS_COLORS = {CLASS_SHEPHERDS_CROOK: "#d62728", CLASS_CANKER: "#ff7f0e", CLASS_BACKGROUND: "#8c8c8c"}


@dataclass
class Symptom:
    """One detected symptom. `number` (1, 2, ... from the ground up) labels it on every picture and table;
    `cluster_index` is its index among the evaluation's predictions; `match`: the marker it was paired with,
    or why none (pipeline/report/facts.py); `views`: how many views' detections are tied to it (0: none is,
    e.g. the map joined detections that each lie apart from it)."""
    number: int
    class_id: int
    position_m: np.ndarray
    voxel_count: int
    mean_confidence: float
    max_confidence: float
    views: int
    best_score: float
    crop_png: bytes
    match: Match = field(default_factory=lambda: Match(""))
    simulated: bool = False
    location: TreeLocation | None = None
    best_viewpoint: int | None = None
    cluster_index: int = 0

    @property
    def class_name(self) -> str:
        return class_name(self.class_id)

    @property
    def matched_marker(self) -> int | None:
        """The marker the one-to-one matching paired it with (None: not paired, or no ground truth)."""
        return self.match.marker if self.match.kind == "paired" else None


def collect_symptoms(grid: Any, symptom_views: Any, evaluation_options: Any, ground_truth: Any | None,
                     frame: TreeFrame | None = None, result: Any | None = None) -> list[Symptom]:
    """Symptoms = the evaluation's predicted symptoms, each with the views that detected it, the best crop,
    its place on the tree (when `frame` is given) and, with ground truth, its match (the marker the strict
    one-to-one matching paired it with, or why none). `result`: the map's EvaluationResult when already
    computed (evaluate_grid(grid, ground_truth, evaluation_options)). Numbered from the lowest up."""
    from pipeline.evaluation.matching import EvaluationOptions, evaluate_grid, predicted_symptoms

    opts = evaluation_options or EvaluationOptions()
    if ground_truth is not None:
        result = result if result is not None else evaluate_grid(grid, ground_truth, opts)
        preds, matches = list(result.predictions), match_detections(result, ground_truth)
    else:
        preds = predicted_symptoms(grid, opts)
        matches = [Match("") for _ in preds]
    tracer = BranchTracer(grid, frame) if frame is not None and preds else None
    out = []
    for i, p in enumerate(preds):
        obs = symptom_views.for_cluster(p.class_id, p.centroid, opts.radius_m) if symptom_views else []
        pos = np.asarray(p.centroid, dtype=float)
        out.append(Symptom(0, int(p.class_id), pos, int(p.voxel_count), float(p.mean_confidence),
                           float(p.max_confidence), len({o.viewpoint for o in obs}),
                           obs[0].score if obs else 0.0, obs[0].crop_png if obs else b"",
                           matches[i], any(o.simulated for o in obs),
                           locate(pos, frame, tracer)[0] if frame is not None else None,
                           obs[0].viewpoint if obs else None, i))
    out.sort(key=lambda s: (round(float(s.position_m[2]), 4), s.cluster_index))
    for n, s in enumerate(out, start=1):
        s.number = n
    return out


CSV_COLUMNS = ["number", "class_name", "height_m", "side", "clock", "distance_from_trunk_m", "branch",
               "x_m", "y_m", "z_m", "mean_confidence", "max_confidence", "voxels", "views", "best_viewpoint",
               "best_detection_score", "matched_marker", "match", "near_marker", "crop", "class_id", "simulated"]
"""symptoms.csv columns: the grower's location first, then the robot frame (base footprint, metres), then
detection detail (best_viewpoint: the view index of timing.csv, 0 = the start pose); matched_marker: the
marker paired one-to-one; match: "paired", "extra", "other class" or "no marker" (pipeline/report/facts.py;
empty without ground truth) and near_marker: the marker that match names (empty for "no marker");
`simulated` is "true" on every row of a simulated run."""


def write_symptoms(symptoms: list[Symptom], run_dir: Path, frame_id: str = "map", simulated: bool = False,
                   frame: TreeFrame | None = None, detector: str = "") -> None:
    """symptoms.csv, symptoms.json (GeoJSON-like FeatureCollection with 3D points; `detector`: which detector
    found them, omitted when "") and crops/*.png."""
    crops = run_dir / "crops"
    crops.mkdir(exist_ok=True)
    sim = "true" if simulated else "false"
    with open(run_dir / "symptoms.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(CSV_COLUMNS)
        for s in symptoms:
            crop = ""
            if s.crop_png:
                crop = f"crops/symptom_{s.number:03d}.png"
                (run_dir / crop).write_bytes(s.crop_png)
            loc = s.location
            w.writerow([s.number, s.class_name,
                        "" if loc is None else f"{loc.height_m:.2f}", "" if loc is None else loc.side,
                        "" if loc is None else loc.clock,
                        "" if loc is None else f"{loc.distance_from_trunk_m:.2f}", "" if loc is None else loc.branch,
                        *(f"{v:.4f}" for v in s.position_m), f"{s.mean_confidence:.3f}", f"{s.max_confidence:.3f}",
                        s.voxel_count, s.views, "" if s.best_viewpoint is None else s.best_viewpoint,
                        f"{s.best_score:.3f}", "" if s.matched_marker is None else s.matched_marker, s.match.kind,
                        "" if s.match.marker is None else s.match.marker, crop,
                        s.class_id, sim])
    doc = {"type": "FeatureCollection", "simulated": simulated, **({"detector": detector} if detector else {}),
           "frame_id": frame_id, "units": "m",
           "tree": None if frame is None else {
               "trunk_xy_m": [round(v, 4) for v in frame.trunk_xy], "trunk_source": frame.trunk_source,
               "ground_z_m": frame.ground_z, "viewer_xy_m": list(frame.viewer_xy),
               "clock": "seen from above facing the trunk from the row: 12 = far side, 3 = right, 6 = row side"},
           "features": [{"type": "Feature", "id": s.number,
                         "geometry": {"type": "Point", "coordinates": [round(float(v), 4) for v in s.position_m]},
                         "properties": {"number": s.number, "class_id": s.class_id, "class_name": s.class_name,
                                        **({} if s.location is None else {
                                            "height_m": round(s.location.height_m, 3), "side": s.location.side,
                                            "clock": s.location.clock,
                                            "distance_from_trunk_m": round(s.location.distance_from_trunk_m, 3),
                                            "branch": s.location.branch,
                                            "where": s.location.describe()}),
                                        "mean_confidence": round(s.mean_confidence, 4),
                                        "max_confidence": round(s.max_confidence, 4), "voxels": s.voxel_count,
                                        "views": s.views, "best_viewpoint": s.best_viewpoint,
                                        "matched_marker": s.matched_marker, "match": s.match.kind,
                                        "near_marker": s.match.marker,
                                        "simulated": simulated, "simulated_detections": s.simulated}}
                        for s in symptoms]}
    (run_dir / "symptoms.json").write_text(json.dumps(doc, indent=1))


def _mpl():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_map_projections(grid: Any, symptoms: list[Symptom], ground_truth: Any | None, path: Path) -> None:
    """Top (x-y) and front (x-z) projections of the occupied voxels in the robot frame, colored by class,
    symptoms marked with their numbers (moved apart with a leader line where they would overlap,
    pipeline/report/labels.py), ground-truth markers as dashed rings."""
    plt = _mpl()
    centers = grid.occupied_voxel_centers()
    idx = np.argwhere(grid.occupied_mask())
    classes = grid.class_ids[tuple(idx.T)] if len(idx) else np.zeros(0, int)
    fig, axes = plt.subplots(1, 2, figsize=(13, 6.5))
    for ax, (a, b, name) in zip(axes, ((0, 1, "top view (x-y)"), (0, 2, "front view (x-z)"))):
        other = [c for c in np.unique(classes) if c not in (CLASS_SHEPHERDS_CROOK, CLASS_CANKER)]
        mask = np.isin(classes, other)
        ax.scatter(centers[mask, a], centers[mask, b], s=3, c="#b0b0b0", alpha=0.5, label="tree (occupied)")
        for cid in (CLASS_SHEPHERDS_CROOK, CLASS_CANKER):
            sel = classes == cid
            if sel.any():
                ax.scatter(centers[sel, a], centers[sel, b], s=6, c=CLASS_COLORS[cid], alpha=0.6)
        if ground_truth is not None:
            for mk in ground_truth.markers:
                p = np.asarray(mk.position)
                ax.scatter(p[a], p[b], s=140, facecolors="none", edgecolors=CLASS_COLORS.get(mk.class_id, "k"),
                           linewidths=1.2, linestyle="--")
        for s in symptoms:
            ax.scatter(s.position_m[a], s.position_m[b], s=90, marker="X", c=CLASS_COLORS.get(s.class_id, "k"),
                       edgecolors="k", linewidths=0.6)
        lo, hi = grid.roi_min, grid.roi_max
        ax.add_patch(plt.Rectangle((lo[a], lo[b]), hi[a] - lo[a], hi[b] - lo[b], fill=False, ec="k", lw=0.8, ls=":"))
        ax.set_xlabel("xyz"[a] + " [m]")
        ax.set_ylabel("xyz"[b] + " [m]")
        ax.set_title(name)
        ax.set_aspect("equal")
    handles = [plt.Line2D([], [], marker="X", ls="", color=CLASS_COLORS[c], label=f"detected {CLASS_NAMES[c]}")
               for c in (CLASS_SHEPHERDS_CROOK, CLASS_CANKER)]
    if ground_truth is not None:
        handles.append(plt.Line2D([], [], marker="o", ls="", mfc="none", color="k", label="ground truth"))
    fig.legend(handles=handles, loc="lower center", ncol=3)
    fig.suptitle("semantic map (robot frame = base footprint)")
    tight_layout(fig, rect=(0, 0.06, 1, 0.97))
    if symptoms:
        fix_axes_box(*axes)        # the axes' boxes and aspect are final: number the symptoms without overlap
        for ax, (a, b) in zip(axes, ((0, 1), (0, 2))):
            to_px = ax.transData
            anchors = to_px.transform(np.array([(s.position_m[a], s.position_m[b]) for s in symptoms], float))
            for s, p in zip(symptoms, place_labels(anchors, 7.0, ax.bbox.extents, gap=1.0,
                                                          beside=True)):
                c = to_px.inverted().transform(p.center)
                ax.plot([s.position_m[a], c[0]], [s.position_m[b], c[1]], color="k", lw=0.6, zorder=4)
                ax.annotate(str(s.number), tuple(c), fontsize=7, ha="center", va="center", zorder=5,
                            bbox={"boxstyle": "circle,pad=0.15", "fc": "white", "ec": "k", "lw": 0.5})
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plot_metrics(views: list[Any], path: Path) -> bool:
    """F1 (paper and strict counting) and coverage over viewpoints; False when there is nothing to plot."""
    if not views:
        return False
    plt = _mpl()
    k = [v.viewpoint for v in views]
    fig, ax = plt.subplots(figsize=(8, 4.5))
    ax.plot(k, [100 * v.coverage for v in views], "b-o", ms=3, label="coverage [%]")
    ax.set_xlabel("viewpoint (0 = the start pose, as in timing.csv)")
    ax.set_ylabel("coverage [%]", color="b")
    ax.set_ylim(0, 100)
    if any(v.mean_f1 is not None for v in views):
        ax2 = ax.twinx()
        ax2.plot(k, [np.nan if v.mean_f1 is None else v.mean_f1 for v in views], "r-o", ms=3, label="F1 (paper)")
        ax2.plot(k, [np.nan if v.mean_f1_strict is None else v.mean_f1_strict for v in views], "r--", label="F1 (strict)")
        ax2.set_ylabel("mean F1", color="r")
        ax2.set_ylim(0, 1)
        ax2.legend(loc="lower right")
    ax.set_title("coverage and F1 over viewpoints")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return True


def plot_timing(views: list[Any], path: Path) -> bool:
    """Seconds per phase per viewpoint, stacked; False when there is nothing to plot."""
    if not views:
        return False
    plt = _mpl()
    phases = list(views[0].timings_s)
    k = np.array([v.viewpoint for v in views])
    bottom = np.zeros(len(views))
    fig, ax = plt.subplots(figsize=(8, 4))
    for p in phases:
        vals = np.array([v.timings_s.get(p, 0.0) for v in views])
        ax.bar(k, vals, bottom=bottom, label=p)
        bottom += vals
    ax.set_xlabel("viewpoint (0 = the start pose, as in timing.csv)")
    ax.set_ylabel("seconds")
    ax.set_title("time per phase")
    ax.legend(ncol=3, fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return True
