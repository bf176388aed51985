"""Evaluation results as bus messages (`topics.EVAL_METRICS`, blightscout.Metrics)."""
from __future__ import annotations

from collections.abc import Mapping

from bus import messages as m
from pipeline.evaluation.matching import EvaluationResult
from pipeline.evaluation.metrics_csv import ViewpointMetrics


def metrics_to_msg(vm: ViewpointMetrics, result: EvaluationResult | None, stamp_ns: int,
                   timings_s: Mapping[str, float] | None = None) -> m.Metrics:
    """Metrics for one viewpoint: voxel counts, coverage (percent), per-class paper P/R/F1 with the strict
    F1 beside it, the mean (paper) F1 over GT classes, and optional per-phase timings (seconds)."""
    msg = m.Metrics(stamp_ns=int(stamp_ns), viewpoint=int(vm.viewpoint), time_s=float(vm.time_s),
                    occupied=int(vm.occupied_voxels), free=int(vm.free_voxels),
                    total=int(vm.occupied_voxels + vm.free_voxels), coverage_percent=float(vm.coverage_percent))
    if result is not None:
        for c in result.classes:
            p, s = result.paper[c], result.strict[c]
            msg.classes.add(class_id=int(c), tp_clusters=p.tp_clusters, fp_clusters=p.fp_clusters,
                            tp_points=p.tp_points, fn_points=p.fn_points, precision=p.precision,
                            recall=p.recall, f1=p.f1, strict_f1=s.f1)
        msg.mean_f1 = result.mean_f1("paper")
    for phase, seconds in (timings_s or {}).items():
        msg.timings.add(phase=str(phase), seconds=float(seconds))
    return msg
