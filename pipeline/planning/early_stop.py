"""When more views add little: the per-inspection budgets and the information-based stop (issue 35).

The inspection loop (pipeline/inspection.py) asks these after each planning step, before it moves the arm:

- the time budget: the next view's planned motion would end past `time_budget_s` on the run's clock
  (metrics.csv Time: seconds of arm motion executed in simulation, which keeps a run deterministic; wall-clock
  seconds since the first evaluation on real hardware);
- the information stop: the planner's expected information gain of its *best* next candidate (the largest
  gain over the reachable candidates, CandidateSummary.best_gain, in the planner's own units: voxels weighted
  by entropy for volumetric/semantic, expected detections for informative) stayed below `gain_ratio` x the
  largest such gain seen in this inspection for `patience` planning steps in a row. A ratio, not an absolute
  gain, so one value fits every planner and tree size; planners without a gain (baseline: NaN) never stop on it.

The view budget ([run] viewpoints) stays the loop's own bound.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

#: LoopOutcome.stopped_by / run.json "stopped_by" / the row's trees.csv "stopped_by": why an inspection ended
STOPPED_BY = ("view_budget", "time_budget", "information", "planner", "no_motion", "fault", "interrupted",
              "failed")


@dataclass(frozen=True)
class EarlyStop:
    """The budgets of one inspection beyond its view count ([run] time_budget_s, stop_gain_ratio, stop_patience).

    Fields:
        time_budget_s: stop before a view whose motion would end past this many seconds on the run's clock
            (module docstring); 0 = no time budget.
        gain_ratio: the information stop's threshold, a fraction of the inspection's peak best gain, in [0, 1);
            0 = off.
        patience: planning steps in a row below the threshold before the stop fires (>= 1).
    """

    time_budget_s: float = 0.0
    gain_ratio: float = 0.0
    patience: int = 2

    def __post_init__(self) -> None:
        if not (isinstance(self.time_budget_s, (int, float)) and self.time_budget_s >= 0):
            raise ValueError(f"time_budget_s: must be >= 0 s (0 = no time budget), got {self.time_budget_s!r}")
        if not (isinstance(self.gain_ratio, (int, float)) and 0.0 <= self.gain_ratio < 1.0):
            raise ValueError(f"stop_gain_ratio: must be in [0, 1) (0 = off), got {self.gain_ratio!r}")
        if not isinstance(self.patience, int) or isinstance(self.patience, bool) or self.patience < 1:
            raise ValueError(f"stop_patience: must be an integer >= 1, got {self.patience!r}")

    def time_exceeded(self, elapsed_s: float, next_motion_s: float) -> str | None:
        """Why the next view is over the time budget (None: it fits)."""
        if self.time_budget_s <= 0:
            return None
        end = float(elapsed_s) + float(next_motion_s)
        if end <= self.time_budget_s:
            return None
        return (f"time budget of {self.time_budget_s:g} s reached (the next view's motion would end at "
                f"{end:.1f} s on the run's clock)")

    def information_low(self, best_gains: Sequence[float | None]) -> str | None:
        """Why the inspection should stop on information (None: go on). `best_gains`: the best candidate's gain
        of every planning step of this inspection so far, oldest first, the step just planned last (None/NaN:
        a step without a gain)."""
        if self.gain_ratio <= 0:
            return None
        gains = [float(g) for g in best_gains if g is not None and math.isfinite(float(g))]
        if len(gains) < self.patience:
            return None
        peak = max(gains)
        if peak <= 0:
            return None
        last = gains[-self.patience:]
        limit = self.gain_ratio * peak
        if all(g < limit for g in last):
            return (f"more views add little: the best next view's expected gain stayed below {self.gain_ratio:g} x "
                    f"the peak {peak:.3f} for {self.patience} planning step{'s' if self.patience > 1 else ''} "
                    f"(last {last[-1]:.3f})")
        return None


__all__ = ["STOPPED_BY", "EarlyStop"]
