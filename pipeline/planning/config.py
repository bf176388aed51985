"""Options of the viewpoint planners: the `[planning]` config section (PlanningConfig) and its tables.

    [planning.candidates]  pipeline.planning.candidates.CandidateOptions (grid, caps, hemisphere, k-means)
    [planning.gain]        pipeline.planning.gain.GainOptions (camera, rays, beta, alpha)
    [planning.gain.camera] pipeline.planning.rays.PlanningCameraOptions
    [planning.gain.rays]   pipeline.planning.rays.RayPatternOptions
    [planning.selection]   SelectionOptions (min IG, stop rule, iteration and feasibility bounds)
    [planning.baseline]    BaselineOptions
    [planning.informative] pipeline.planning.detection_model.InformativeOptions (our detection-aware NBV)

Defaults are the paper's experiment values (reference/UPSTREAM.md §2, appendix) except where a field says
it bounds something the paper left unbounded.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from pipeline.planning.candidates import CandidateOptions
from pipeline.planning.detection_model import InformativeOptions
from pipeline.planning.gain import GainOptions

STOP_RULES = ("popped", "best_gain")


@dataclass(frozen=True)
class SelectionOptions:
    """How NBV planners pick among scored candidates (the paper's values by default).

    Fields:
        min_information_gain: stop threshold on IG (paper 1.0; 0.1 in its large-ROI runs).
        stop_rule: "popped" = stop if the utility-max candidate's IG < threshold (paper); "best_gain" =
            ignore candidates below the threshold and stop only when none is left (fix).
        max_iterations: stop after this many planned viewpoints (paper 100; its plots show 30).
        max_feasibility_attempts: candidates tried for feasibility per step (paper: unlimited = None).
        max_feasibility_time_s: wall-clock budget for feasibility checks per step (paper: None; default None:
            the attempt limit bounds the step, and a time limit would make the outcome depend on the machine).
        frontiers_include_occupied: frontiers are free voxels next to unknown (paper's code, False) or
            also occupied ones (the paper's text, True).
        low_confidence_tau: semantic targets are occupied voxels with confidence <= tau (paper 1.0:
            every occupied voxel, background included).
        report_top_k: the best-utility candidates listed in each decision's summary (for viewers/logs).
    """

    min_information_gain: float = 1.0
    stop_rule: str = "popped"
    max_iterations: int | None = 100
    max_feasibility_attempts: int | None = 200
    max_feasibility_time_s: float | None = None
    frontiers_include_occupied: bool = False
    low_confidence_tau: float = 1.0
    report_top_k: int = 20

    def __post_init__(self) -> None:
        if not isinstance(self.report_top_k, int) or self.report_top_k < 0:
            raise ValueError(f"report_top_k: must be an integer >= 0, got {self.report_top_k!r}")
        if not self.min_information_gain >= 0.0:
            raise ValueError(f"min_information_gain: must be >= 0, got {self.min_information_gain}")
        if self.stop_rule not in STOP_RULES:
            raise ValueError(f"stop_rule: must be one of {STOP_RULES}, got {self.stop_rule!r}")
        if self.max_iterations is not None and (not isinstance(self.max_iterations, int) or self.max_iterations < 1):
            raise ValueError(f"max_iterations: must be None or an integer >= 1, got {self.max_iterations!r}")
        if self.max_feasibility_attempts is not None and (
                not isinstance(self.max_feasibility_attempts, int) or self.max_feasibility_attempts < 1):
            raise ValueError(f"max_feasibility_attempts: must be None or an integer >= 1, "
                             f"got {self.max_feasibility_attempts!r}")
        if self.max_feasibility_time_s is not None and not self.max_feasibility_time_s > 0.0:
            raise ValueError(f"max_feasibility_time_s: must be None or > 0, got {self.max_feasibility_time_s}")
        if not 0.0 <= self.low_confidence_tau <= 1.0:
            raise ValueError(f"low_confidence_tau: must be in [0, 1], got {self.low_confidence_tau}")


@dataclass(frozen=True)
class BaselineOptions:
    """The baseline planner.

    Fields:
        max_viewpoints: stop after this many viewpoints (paper: None = visit the whole grid).
    """

    max_viewpoints: int | None = None

    def __post_init__(self) -> None:
        if self.max_viewpoints is not None and (not isinstance(self.max_viewpoints, int) or self.max_viewpoints < 1):
            raise ValueError(f"max_viewpoints: must be None or an integer >= 1, got {self.max_viewpoints!r}")


@dataclass(frozen=True)
class PlanningConfig:
    """Everything the planners are configured with (the `[planning]` section and its sub-tables)."""

    candidates: CandidateOptions = field(default_factory=CandidateOptions)
    gain: GainOptions = field(default_factory=GainOptions)
    selection: SelectionOptions = field(default_factory=SelectionOptions)
    baseline: BaselineOptions = field(default_factory=BaselineOptions)
    informative: InformativeOptions = field(default_factory=InformativeOptions)


#: The name the planners' code uses.
PlannerConfig = PlanningConfig
