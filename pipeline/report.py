"""The grower's outputs of a run: detected symptoms (CSV, JSON), map plots, metric plots, report.html.

Symptoms are the map's clusters (6-connected voxels of one symptom class) after the evaluation filters, each
with its 3D position (map frame = the robot's base footprint, metres), class, confidence, the number of
views that detected it and the best image crop of it. When ground truth is known each symptom also names the
marker it matched, and the plots show F1 and coverage over viewpoints.
"""
from __future__ import annotations

import base64
import csv
import html
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.mapping.config import CLASS_BACKGROUND, CLASS_CANKER, CLASS_SHEPHERDS_CROOK

CLASS_NAMES = {CLASS_SHEPHERDS_CROOK: "shepherd's crook", CLASS_CANKER: "canker", CLASS_BACKGROUND: "background"}
CLASS_COLORS = {CLASS_SHEPHERDS_CROOK: "#d62728", CLASS_CANKER: "#ff7f0e", CLASS_BACKGROUND: "#8c8c8c"}


@dataclass
class Symptom:
    symptom_id: int
    class_id: int
    position_m: np.ndarray
    voxel_count: int
    mean_confidence: float
    max_confidence: float
    views: int
    best_score: float
    crop_png: bytes
    matched_marker: int | None = None
    simulated: bool = False

    @property
    def class_name(self) -> str:
        return CLASS_NAMES.get(self.class_id, f"class {self.class_id}")


def collect_symptoms(grid: Any, symptom_views: Any, evaluation_options: Any, ground_truth: Any | None) -> list[Symptom]:
    """Symptoms = the evaluation's predicted symptoms (the map's clusters after its filters), each with the
    views that detected it and the best crop; with ground truth, the marker the strict one-to-one matching
    paired it with."""
    from pipeline.evaluation.matching import EvaluationOptions, evaluate_grid, predicted_symptoms

    opts = evaluation_options or EvaluationOptions()
    if ground_truth is not None:
        result = evaluate_grid(grid, ground_truth, opts)
        preds, marker_of = list(result.predictions), dict(result.strict_pairs)
    else:
        preds, marker_of = predicted_symptoms(grid, opts), {}
    out = []
    for i, p in enumerate(preds):
        obs = symptom_views.for_cluster(p.class_id, p.centroid, opts.radius_m) if symptom_views else []
        out.append(Symptom(i, int(p.class_id), np.asarray(p.centroid, dtype=float), int(p.voxel_count),
                           float(p.mean_confidence), float(p.max_confidence), len({o.viewpoint for o in obs}),
                           obs[0].score if obs else 0.0, obs[0].crop_png if obs else b"",
                           marker_of.get(i), any(o.simulated for o in obs)))
    return out


def write_symptoms(symptoms: list[Symptom], run_dir: Path, frame_id: str = "map") -> None:
    """symptoms.csv and symptoms.json (GeoJSON-like FeatureCollection with 3D points), crops/*.png."""
    crops = run_dir / "crops"
    crops.mkdir(exist_ok=True)
    with open(run_dir / "symptoms.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["id", "class_id", "class_name", "x_m", "y_m", "z_m", "mean_confidence", "max_confidence",
                    "voxels", "views", "best_detection_score", "matched_marker", "crop"])
        for s in symptoms:
            crop = ""
            if s.crop_png:
                crop = f"crops/symptom_{s.symptom_id:03d}.png"
                (run_dir / crop).write_bytes(s.crop_png)
            w.writerow([s.symptom_id, s.class_id, s.class_name, *(f"{v:.4f}" for v in s.position_m),
                        f"{s.mean_confidence:.3f}", f"{s.max_confidence:.3f}", s.voxel_count, s.views,
                        f"{s.best_score:.3f}", "" if s.matched_marker is None else s.matched_marker, crop])
    doc = {"type": "FeatureCollection", "frame_id": frame_id, "units": "m",
           "features": [{"type": "Feature", "id": s.symptom_id,
                         "geometry": {"type": "Point", "coordinates": [round(float(v), 4) for v in s.position_m]},
                         "properties": {"class_id": s.class_id, "class_name": s.class_name,
                                        "mean_confidence": round(s.mean_confidence, 4),
                                        "max_confidence": round(s.max_confidence, 4), "voxels": s.voxel_count,
                                        "views": s.views, "matched_marker": s.matched_marker,
                                        "simulated_detections": s.simulated}} for s in symptoms]}
    (run_dir / "symptoms.json").write_text(json.dumps(doc, indent=1))


def _mpl():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_map_projections(grid: Any, symptoms: list[Symptom], ground_truth: Any | None, path: Path) -> None:
    """Top (x-y) and front (x-z) projections of the occupied voxels, colored by class, symptoms marked."""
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
            ax.annotate(str(s.symptom_id), (s.position_m[a], s.position_m[b]), fontsize=7, xytext=(4, 4),
                        textcoords="offset points")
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
    fig.suptitle("semantic map (map frame = robot base footprint)")
    fig.tight_layout(rect=(0, 0.06, 1, 0.97))
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_metrics(views: list[Any], path: Path) -> bool:
    """F1 (paper and strict counting) and coverage over viewpoints; False when there is nothing to plot."""
    if not views:
        return False
    plt = _mpl()
    k = [v.viewpoint for v in views]
    fig, ax = plt.subplots(figsize=(8, 4.5))
    ax.plot(k, [100 * v.coverage for v in views], "b-o", ms=3, label="coverage [%]")
    ax.set_xlabel("viewpoint")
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
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def plot_timing(views: list[Any], path: Path) -> bool:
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
    ax.set_xlabel("viewpoint")
    ax.set_ylabel("seconds")
    ax.set_title("time per phase")
    ax.legend(ncol=3, fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def _img(path: Path) -> str:
    return f'<img src="data:image/png;base64,{base64.b64encode(path.read_bytes()).decode()}" style="max-width:100%">'


def write_report(run_dir: Path, title: str, summary: dict[str, Any], symptoms: list[Symptom],
                 plots: list[Path], simulated: bool) -> Path:
    """report.html: the summary, the plots, and a table of symptoms with their best crops (self-contained)."""
    rows = []
    for s in symptoms:
        crop = (f'<img src="data:image/png;base64,{base64.b64encode(s.crop_png).decode()}" height="96">'
                if s.crop_png else "")
        rows.append(
            f"<tr><td>{s.symptom_id}</td><td style='color:{CLASS_COLORS.get(s.class_id, '#000')}'>"
            f"{html.escape(s.class_name)}</td><td>{s.position_m[0]:.3f}</td><td>{s.position_m[1]:.3f}</td>"
            f"<td>{s.position_m[2]:.3f}</td><td>{s.mean_confidence:.2f}</td><td>{s.views}</td>"
            f"<td>{'' if s.matched_marker is None else s.matched_marker}</td><td>{crop}</td></tr>")
    summary_rows = "".join(f"<tr><th>{html.escape(str(k))}</th><td>{html.escape(str(v))}</td></tr>"
                           for k, v in summary.items())
    banner = ("<p style='background:#fff3cd;padding:8px'>SIMULATED run: fake hardware, a simulated tree and a "
              "simulated (oracle) detector. Numbers describe the simulation, not an orchard.</p>" if simulated else "")
    doc = f"""<!doctype html><html><head><meta charset="utf-8"><title>{html.escape(title)}</title>
<style>body{{font-family:sans-serif;max-width:1200px;margin:auto}} table{{border-collapse:collapse}}
td,th{{border:1px solid #ccc;padding:4px 8px;text-align:left}}</style></head><body>
<h1>{html.escape(title)}</h1>{banner}
<h2>Summary</h2><table>{summary_rows}</table>
<h2>Where the symptoms are</h2>
<p>Positions in metres in the robot's base-footprint frame (x forward, y left, z up).</p>
<table><tr><th>id</th><th>class</th><th>x</th><th>y</th><th>z</th><th>confidence</th><th>views</th>
<th>GT marker</th><th>best view</th></tr>{''.join(rows) or '<tr><td colspan=9>no symptoms detected</td></tr>'}</table>
<h2>Plots</h2>{''.join(_img(p) for p in plots if p.exists())}
<p>Files: symptoms.csv, symptoms.json, metrics.csv, timing.csv, map.npz, map.bt, map.ot, recording.mcap.</p>
</body></html>"""
    out = run_dir / "report.html"
    out.write_text(doc)
    return out
