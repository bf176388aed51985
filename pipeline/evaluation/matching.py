"""Predicted symptoms vs ground truth: the paper's asymmetric per-class precision/recall/F1 and a strict
one-to-one variant.

Predictions are clusters of connected occupied voxels of one class; each cluster's centroid is a predicted
symptom location. A cluster and a GT point "meet" if |centroid - gt| <= t (t = 0.10 m by default; the
paper's simulation runs used 0.08 m).

Paper counting (UPSTREAM.md §4.2-4.3, reproduced exactly, including its double counting). For each GT point
g: correct(g) = clusters of g's class within t, mismatch(g) = clusters of other classes within t. A cluster
within t of any GT point is "matched". For class c:

* TP_clusters = sum over class-c GT points g of |correct(g)|   (a cluster near two GT points counts twice)
* FP_clusters = #unmatched class-c clusters + #(class-c clusters in mismatch lists, with multiplicity)
* TP_points   = #class-c GT points with correct(g) non-empty
* FN_points   = #class-c GT points with no cluster within t + #class-c GT points with mismatch(g)
  non-empty   (a GT point with both correct and mismatched clusters is both TP and FN)
* P = TP_clusters / (TP_clusters + FP_clusters), R = TP_points / (TP_points + FN_points), each 0 when its
  denominator is 0; F1 = 2PR / (P + R), 0 when P + R = 0.

Strict counting: per class, a maximum-cardinality one-to-one assignment of class-c clusters to class-c GT
points within t (minimum total distance among those); TP = assigned pairs, FP = class-c clusters left
over, FN = class-c GT points left over; P = TP/(TP+FP), R = TP/(TP+FN).

Classes evaluated = the unique class ids of the GT; the summary F1 is the mean of the per-class F1.
"""
from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import linear_sum_assignment

from pipeline.evaluation.config import EvaluationOptions

COUNTING_RULES = ("paper", "strict")


class GroundTruthOutsideRoiError(ValueError):
    """A ground-truth point lies outside the map's ROI box (the paper's code aborts on this too)."""


@dataclass(frozen=True)
class PredictedSymptom:
    """One predicted symptom: a cluster's class, centroid (3,) in metres (map frame) and support."""

    class_id: int
    centroid: np.ndarray
    voxel_count: int = 1
    mean_confidence: float = float("nan")
    max_confidence: float = float("nan")

    @staticmethod
    def from_cluster(cluster: Any) -> "PredictedSymptom":
        """From any object with class_id and centroid (and optionally voxel_count, mean/max_confidence)."""
        return PredictedSymptom(int(cluster.class_id), np.asarray(cluster.centroid, dtype=np.float64).reshape(3),
                                int(getattr(cluster, "voxel_count", 1)),
                                float(getattr(cluster, "mean_confidence", float("nan"))),
                                float(getattr(cluster, "max_confidence", float("nan"))))


@dataclass(frozen=True)
class ClassMetrics:
    """Counts and scores of one class under one counting rule."""

    class_id: int
    tp_clusters: int
    fp_clusters: int
    tp_points: int
    fn_points: int
    precision: float
    recall: float
    f1: float


@dataclass(frozen=True)
class GtMatch:
    """Which clusters (indices into EvaluationResult.predictions) lie within t of one GT marker."""

    marker_id: int
    class_id: int
    correct: tuple[int, ...]
    mismatched: tuple[int, ...]


@dataclass(frozen=True)
class EvaluationResult:
    """Both counting rules' per-class metrics, their mean F1, and the match lists behind them."""

    radius_m: float
    classes: tuple[int, ...]
    paper: dict[int, ClassMetrics]
    strict: dict[int, ClassMetrics]
    predictions: tuple[PredictedSymptom, ...]
    gt_matches: tuple[GtMatch, ...]
    unmatched_clusters: tuple[int, ...]
    strict_pairs: tuple[tuple[int, int], ...] = field(default_factory=tuple)  # (cluster index, marker id)

    def metrics(self, counting: str = "paper") -> dict[int, ClassMetrics]:
        if counting == "paper":
            return self.paper
        if counting == "strict":
            return self.strict
        raise ValueError(f"counting: must be one of {COUNTING_RULES}, got {counting!r}")

    def mean_f1(self, counting: str = "paper") -> float:
        """Mean over GT classes of the per-class F1 (0 if the GT has no classes)."""
        m = self.metrics(counting)
        return float(np.mean([v.f1 for v in m.values()])) if m else 0.0

    @property
    def mean_f1_paper(self) -> float:
        return self.mean_f1("paper")

    @property
    def mean_f1_strict(self) -> float:
        return self.mean_f1("strict")


def _scores(tp_c: int, fp_c: int, tp_p: int, fn_p: int) -> tuple[float, float, float]:
    p = tp_c / (tp_c + fp_c) if tp_c + fp_c > 0 else 0.0
    r = tp_p / (tp_p + fn_p) if tp_p + fn_p > 0 else 0.0
    f1 = 2.0 * p * r / (p + r) if p + r > 0 else 0.0
    return p, r, f1


def _gt_arrays(gt: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    markers = list(gt.markers)
    pos = np.array([np.asarray(m.position, dtype=np.float64).reshape(3) for m in markers]).reshape(-1, 3)
    cls = np.array([int(m.class_id) for m in markers], dtype=np.int64)
    ids = np.array([int(m.id) for m in markers], dtype=np.int64)
    return pos, cls, ids


def check_gt_in_roi(gt: Any, roi_min: np.ndarray, roi_max: np.ndarray) -> None:
    """Raise GroundTruthOutsideRoiError naming the first GT marker outside the box [roi_min, roi_max]."""
    lo, hi = np.asarray(roi_min, dtype=np.float64), np.asarray(roi_max, dtype=np.float64)
    for m in gt.markers:
        p = np.asarray(m.position, dtype=np.float64)
        if np.any(p < lo) or np.any(p > hi):
            raise GroundTruthOutsideRoiError(
                f"ground truth marker {m.id} (class {m.class_id}) at {p.tolist()} is outside the ROI box "
                f"{lo.tolist()} -> {hi.tolist()}; check the GT frame_id and the ROI")


def match_clusters(clusters: Iterable[Any], gt: Any, radius_m: float = 0.10,
                   roi: tuple[Sequence[float], Sequence[float]] | None = None,
                   classes: Sequence[int] | None = None) -> EvaluationResult:
    """Match predicted clusters (objects with class_id and centroid (3,), map frame) to the GT markers of
    `gt` (a calib.ground_truth.GroundTruth, positions already in the map frame) within radius_m, and count
    both ways (module docstring). roi = (roi_min, roi_max) checks that every GT point is inside it.
    classes: the classes to report (default: the unique GT class ids)."""
    if not radius_m > 0.0:
        raise ValueError(f"radius_m: must be > 0, got {radius_m}")
    preds = tuple(c if isinstance(c, PredictedSymptom) else PredictedSymptom.from_cluster(c) for c in clusters)
    if roi is not None:
        check_gt_in_roi(gt, roi[0], roi[1])
    gpos, gcls, gids = _gt_arrays(gt)
    ccls = np.array([p.class_id for p in preds], dtype=np.int64)
    cpos = np.array([p.centroid for p in preds], dtype=np.float64).reshape(-1, 3)
    eval_classes = tuple(sorted(set(gcls.tolist()))) if classes is None else tuple(int(c) for c in classes)

    # near[j, i]: cluster i within t of GT point j (<=, as the paper's code)
    d = np.linalg.norm(gpos[:, None, :] - cpos[None, :, :], axis=2) if len(preds) and len(gpos) \
        else np.zeros((len(gpos), len(preds)))
    near = d <= radius_m
    same = gcls[:, None] == ccls[None, :]
    correct = near & same
    mism = near & ~same
    matched_cluster = near.any(axis=0)
    gt_matches = tuple(GtMatch(int(gids[j]), int(gcls[j]), tuple(np.flatnonzero(correct[j]).tolist()),
                               tuple(np.flatnonzero(mism[j]).tolist())) for j in range(len(gpos)))
    unmatched = tuple(np.flatnonzero(~matched_cluster).tolist())

    paper: dict[int, ClassMetrics] = {}
    strict: dict[int, ClassMetrics] = {}
    pairs: list[tuple[int, int]] = []
    for c in eval_classes:
        g_c = gcls == c
        tp_c = int(correct[g_c].sum())
        fp_c = int(np.count_nonzero(~matched_cluster & (ccls == c))) + int(mism[:, ccls == c].sum())
        tp_p = int(np.count_nonzero(correct[g_c].any(axis=1)))
        fn_p = int(np.count_nonzero(~near[g_c].any(axis=1))) + int(np.count_nonzero(mism[g_c].any(axis=1)))
        paper[c] = ClassMetrics(c, tp_c, fp_c, tp_p, fn_p, *_scores(tp_c, fp_c, tp_p, fn_p))

        # strict one-to-one: maximum-cardinality, then minimum-distance assignment within t
        gi = np.flatnonzero(g_c)
        ci = np.flatnonzero(ccls == c)
        tp = 0
        if len(gi) and len(ci):
            sub = d[np.ix_(gi, ci)]
            ok = sub <= radius_m
            big = 1e6 * (1.0 + radius_m * min(len(gi), len(ci)))
            cost = np.where(ok, sub, big)
            rows, cols = linear_sum_assignment(cost)
            for r_, c_ in zip(rows, cols):
                if ok[r_, c_]:
                    tp += 1
                    pairs.append((int(ci[c_]), int(gids[gi[r_]])))
        fp, fn = len(ci) - tp, len(gi) - tp
        strict[c] = ClassMetrics(c, tp, fp, tp, fn, *_scores(tp, fp, tp, fn))

    return EvaluationResult(float(radius_m), eval_classes, paper, strict, preds, gt_matches, unmatched,
                            tuple(pairs))


def predicted_symptoms(grid: Any, options: EvaluationOptions | None = None) -> list[PredictedSymptom]:
    """Clusters of the map as predicted symptoms: grid.clusters(min_size, min_confidence) (6-connected
    same-class occupied voxels, background and unset excluded by the map), centroid = mean voxel centre."""
    opt = options or EvaluationOptions()
    return [PredictedSymptom.from_cluster(c)
            for c in grid.clusters(min_size=opt.min_cluster_voxels, min_confidence=opt.min_cluster_confidence)]


def evaluate_grid(grid: Any, gt: Any, options: EvaluationOptions | None = None) -> EvaluationResult:
    """match_clusters(predicted_symptoms(grid), gt, radius_m) with the GT checked against the map's ROI."""
    opt = options or EvaluationOptions()
    roi = (grid.roi_min, grid.roi_max) if opt.require_gt_in_roi else None
    return match_clusters(predicted_symptoms(grid, opt), gt, opt.radius_m, roi=roi)
