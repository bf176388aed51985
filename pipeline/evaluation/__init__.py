"""Evaluation: predicted symptoms vs ground truth (paper and strict counting), coverage, metrics.csv."""
from pipeline.evaluation.config import EvaluationConfig, EvaluationOptions
from pipeline.evaluation.matching import (
    COUNTING_RULES,
    ClassMetrics,
    EvaluationResult,
    GroundTruthOutsideRoiError,
    GtMatch,
    PredictedSymptom,
    check_gt_in_roi,
    evaluate_grid,
    match_clusters,
    predicted_symptoms,
)
from pipeline.evaluation.metrics_csv import (
    METRICS_CSV_HEADER,
    PAPER_METRICS_CSV_HEADER,
    MetricsCsvWriter,
    ViewpointMetrics,
    format_rows,
    viewpoint_metrics,
)

__all__ = [
    "COUNTING_RULES", "METRICS_CSV_HEADER", "PAPER_METRICS_CSV_HEADER", "ClassMetrics", "EvaluationConfig", "EvaluationOptions", "EvaluationResult",
    "GroundTruthOutsideRoiError", "GtMatch", "MetricsCsvWriter", "PredictedSymptom", "ViewpointMetrics",
    "check_gt_in_roi", "evaluate_grid", "format_rows", "match_clusters", "predicted_symptoms",
    "viewpoint_metrics",
]
