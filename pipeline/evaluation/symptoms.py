"""Detected symptoms for the grower: `symptoms.csv` and a GeoJSON-like `symptoms.json`.

One record per predicted symptom (a map cluster): id, class id and name, centroid x/y/z (metres, map frame =
robot base footprint), voxel count, mean and max confidence, and, when an evaluation is given, the id of the
ground-truth marker it was paired with by the strict one-to-one matching (empty/null if none).
"""
from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path

from pipeline.evaluation.matching import EvaluationResult, PredictedSymptom

CLASS_NAMES = {0: "shepherds_crook", 1: "canker"}
SYMPTOMS_CSV_HEADER = "id,class_id,class_name,x_m,y_m,z_m,voxel_count,mean_confidence,max_confidence,gt_marker_id"


def _num(v: float) -> float | None:
    return None if v != v else float(v)      # NaN (unknown) -> null


def _gt_of(result: EvaluationResult | None) -> dict[int, int]:
    return {} if result is None else {ci: gid for ci, gid in result.strict_pairs}


def write_symptoms_csv(path: str | os.PathLike, symptoms: Sequence[PredictedSymptom],
                       result: EvaluationResult | None = None) -> Path:
    """Write symptoms (in the order given; id = index) to a CSV file; returns its path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    gt = _gt_of(result)
    lines = [SYMPTOMS_CSV_HEADER]
    for i, s in enumerate(symptoms):
        x, y, z = (float(v) for v in s.centroid)
        lines.append(f"{i},{s.class_id},{CLASS_NAMES.get(s.class_id, str(s.class_id))},{x:.4f},{y:.4f},{z:.4f},"
                     f"{s.voxel_count},{s.mean_confidence:.4f},{s.max_confidence:.4f},{gt.get(i, '')}")
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def symptoms_feature_collection(symptoms: Sequence[PredictedSymptom], frame_id: str,
                                result: EvaluationResult | None = None) -> dict:
    """GeoJSON-like FeatureCollection: Point geometries with 3D coordinates in metres in `frame_id`."""
    gt = _gt_of(result)
    feats = []
    for i, s in enumerate(symptoms):
        feats.append({"type": "Feature", "id": i,
                      "geometry": {"type": "Point", "coordinates": [round(float(v), 5) for v in s.centroid]},
                      "properties": {"class_id": int(s.class_id),
                                     "class_name": CLASS_NAMES.get(s.class_id, str(s.class_id)),
                                     "voxel_count": int(s.voxel_count),
                                     "mean_confidence": _num(s.mean_confidence),
                                     "max_confidence": _num(s.max_confidence),
                                     "gt_marker_id": gt.get(i)}})
    return {"type": "FeatureCollection", "frame_id": frame_id, "units": "m", "features": feats}


def write_symptoms_json(path: str | os.PathLike, symptoms: Sequence[PredictedSymptom], frame_id: str,
                        result: EvaluationResult | None = None) -> Path:
    """Write symptoms_feature_collection(...) as indented JSON; returns its path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(symptoms_feature_collection(symptoms, frame_id, result), indent=1,
                               allow_nan=False) + "\n", encoding="utf-8")
    return path
