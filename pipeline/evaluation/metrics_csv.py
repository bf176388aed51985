"""`metrics.csv` in the format of the paper's code (`NBVVisualizer::logAllMetricsToCSV`, UPSTREAM.md §4.6),
plus the paper's own coverage and a `Simulated` flag as last columns.

Header::

    Viewpoint,Time,Occupied_Voxels,Free_Voxels,Total_Voxels,Coverage_Percent,Class_ID,TP_Clusters,
    FP_Clusters,TP_Points,FN_Points,Precision,Recall,F1_Score,Coverage_Paper_Percent[,Simulated]

The first 14 columns are the paper's, in its order and formatting; a reader that looks columns up by name
(the paper's replot_metrics.py) reads the file unchanged. One row per (viewpoint, evaluated class);
viewpoint 0 is the first observation (from the home pose); Time is seconds since the first evaluation on
the run's clock (3 decimals; wall-clock on hardware, the executed arm motion time in simulation, so a
simulated run's file is the same for the same config and seed); Total_Voxels = occupied + free.
Two coverages, both percent with 2 decimals:
- Coverage_Percent (ours): known voxels whose centre lies inside the ROI / voxels whose centre lies inside
  the ROI, at most 100 (`SemanticOccupancyGrid.coverage`);
- Coverage_Paper_Percent: the paper's `calculateCoverage` exactly: known leaves of the key-inclusive box /
  (ROI volume / res^3); it can exceed 100 (up to about 107-114 for the paper's ROIs) and reads higher than
  ours on the same map: its box holds more voxels than the ROI's volume (`SemanticOccupancyGrid.coverage_paper`).
Precision, Recall and F1_Score have 4 decimals. A viewpoint without class metrics gets one row with the
class columns empty. A writer given `simulated` adds a last column `Simulated` (1 = simulated run, 0 =
real), so the file itself says what it measured. Rows are appended and flushed as each viewpoint is
evaluated, so a killed run keeps every finished viewpoint (the paper rewrote the whole file after each view;
the content is the same). A resumed run goes on in the columns its file already has.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pipeline.evaluation.matching import EvaluationResult

PAPER_METRICS_CSV_HEADER = ("Viewpoint,Time,Occupied_Voxels,Free_Voxels,Total_Voxels,Coverage_Percent,Class_ID,"
                            "TP_Clusters,FP_Clusters,TP_Points,FN_Points,Precision,Recall,F1_Score")
METRICS_CSV_HEADER = PAPER_METRICS_CSV_HEADER + ",Coverage_Paper_Percent"


@dataclass(frozen=True)
class ViewpointMetrics:
    """The map-level numbers of one evaluated viewpoint.

    Fields:
        viewpoint: 0 for the first observation, then 1, 2, ...
        time_s: seconds since the first evaluation.
        occupied_voxels / free_voxels: known voxel counts of the map.
        coverage_percent: ours, 100 * known / total voxel centres inside the ROI.
        coverage_paper_percent: the paper's, 100 * known voxels of the key-inclusive box / (ROI volume /
            res^3) (NaN when the map cannot say: written as an empty cell).
    """

    viewpoint: int
    time_s: float
    occupied_voxels: int
    free_voxels: int
    coverage_percent: float
    coverage_paper_percent: float = math.nan


def format_rows(vm: ViewpointMetrics, result: EvaluationResult | None, counting: str = "paper") -> list[str]:
    """The CSV lines (without newline) of one viewpoint under one counting rule."""
    head = (f"{vm.viewpoint},{vm.time_s:.3f},{vm.occupied_voxels},{vm.free_voxels},"
            f"{vm.occupied_voxels + vm.free_voxels},{vm.coverage_percent:.2f}")
    paper_cov = "" if math.isnan(vm.coverage_paper_percent) else f"{vm.coverage_paper_percent:.2f}"
    metrics = result.metrics(counting) if result is not None else {}
    if not metrics:
        return [f"{head},,,,,,,,,{paper_cov}"]
    return [f"{head},{m.class_id},{m.tp_clusters},{m.fp_clusters},{m.tp_points},{m.fn_points},"
            f"{m.precision:.4f},{m.recall:.4f},{m.f1:.4f},{paper_cov}" for m in (metrics[c] for c in sorted(metrics))]


class MetricsCsvWriter:
    """Appends one viewpoint's rows at a time to a metrics CSV with the paper's header.

    counting: "paper" (the paper's asymmetric counts) or "strict" (one-to-one); write two files for both.
    append: continue an existing file (a resumed run): its header must be the one this writer writes, and new
    viewpoints must come after its last one; a missing or empty file is started fresh.
    simulated: None writes no `Simulated` column; True/False adds it (1/0) after Coverage_Paper_Percent.
    Use as a context manager or call close().
    """

    def __init__(self, path: str | os.PathLike, counting: str = "paper", append: bool = False,
                 simulated: bool | None = None) -> None:
        if counting not in ("paper", "strict"):
            raise ValueError(f"counting: must be 'paper' or 'strict', got {counting!r}")
        self.path = Path(path)
        self.counting = counting
        self.header = METRICS_CSV_HEADER + ("" if simulated is None else ",Simulated")
        self._suffix = "" if simulated is None else (",1" if simulated else ",0")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._last_viewpoint = -1
        existing = self.path.read_text(encoding="utf-8").splitlines() if append and self.path.exists() else []
        self._paper_coverage = True
        if existing:
            # a file written before the later columns (Coverage_Paper_Percent, Simulated): keep its format
            h = existing[0].strip()
            known = (PAPER_METRICS_CSV_HEADER, METRICS_CSV_HEADER)
            if h not in known + tuple(k + ",Simulated" for k in known) or (
                    h.endswith(",Simulated") and simulated is None):
                raise ValueError(f"{self.path}: cannot append, its header is not the metrics header "
                                 f"(got {existing[0][:80]!r})")
            self.header = h
            self._paper_coverage = h.startswith(METRICS_CSV_HEADER)
            if not h.endswith(",Simulated"):
                self._suffix = ""
            for line in existing[1:]:
                try:
                    self._last_viewpoint = max(self._last_viewpoint, int(line.split(",", 1)[0]))
                except ValueError:
                    raise ValueError(f"{self.path}: cannot append, bad row {line[:80]!r}") from None
            self._f = open(self.path, "a", encoding="utf-8", newline="")
        else:
            self._f = open(self.path, "w", encoding="utf-8", newline="")
            self._f.write(self.header + "\n")
            self._f.flush()

    def write(self, vm: ViewpointMetrics, result: EvaluationResult | None) -> None:
        """Append the rows of viewpoint vm (viewpoints must increase) and flush."""
        if self._f.closed:
            raise ValueError(f"{self.path}: writer is closed")
        if vm.viewpoint <= self._last_viewpoint:
            raise ValueError(f"{self.path}: viewpoint must increase, got {vm.viewpoint} after {self._last_viewpoint}")
        if not math.isfinite(vm.time_s) or not math.isfinite(vm.coverage_percent):
            raise ValueError(f"{self.path}: time_s and coverage_percent must be finite, got {vm}")
        for line in format_rows(vm, result, self.counting):
            if not self._paper_coverage:
                line = line.rsplit(",", 1)[0]
            self._f.write(line + self._suffix + "\n")
        self._f.flush()
        self._last_viewpoint = vm.viewpoint

    def write_grid(self, viewpoint: int, time_s: float, grid: Any, result: EvaluationResult | None) -> ViewpointMetrics:
        """Append viewpoint rows with the counts and coverage taken from the map; returns them."""
        vm = viewpoint_metrics(viewpoint, time_s, grid)
        self.write(vm, result)
        return vm

    def close(self) -> None:
        if not self._f.closed:
            self._f.close()

    def __enter__(self) -> "MetricsCsvWriter":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def viewpoint_metrics(viewpoint: int, time_s: float, grid: Any) -> ViewpointMetrics:
    """ViewpointMetrics from a map: occupied/free counts, coverage() * 100 and coverage_paper() * 100."""
    occ, free = _counts(grid)
    paper = 100.0 * float(grid.coverage_paper()) if hasattr(grid, "coverage_paper") else math.nan
    return ViewpointMetrics(int(viewpoint), float(time_s), occ, free, 100.0 * float(grid.coverage()), paper)


def _counts(grid: Any) -> tuple[int, int]:
    """(occupied, free) voxel counts from the map, whatever name it gives them."""
    for occ_name, free_name in (("occupied_count", "free_count"), ("n_occupied", "n_free")):
        if hasattr(grid, occ_name) and hasattr(grid, free_name):
            o, f = getattr(grid, occ_name), getattr(grid, free_name)
            return int(o() if callable(o) else o), int(f() if callable(f) else f)
    counts = getattr(grid, "counts", None)
    if counts is not None:
        c = counts() if callable(counts) else counts
        if isinstance(c, dict):
            return int(c["occupied"]), int(c["free"])
        if hasattr(c, "occupied"):
            return int(c.occupied), int(c.free)
        return int(c[0]), int(c[1])
    raise TypeError(f"grid: cannot read occupied/free counts from {type(grid).__name__}")
