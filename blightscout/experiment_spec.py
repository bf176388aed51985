"""What one run of an experiment is (blightscout/experiment.py): a RunSpec (one tree, planner, run number, seed),
and the worker's `row` argument of a spec. Below experiment, experiment_ray and experiment_rows, which all
need it, so none of them imports another for it."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any


@dataclass(frozen=True)
class RunSpec:
    tree: int
    planner: str
    run: int
    seed: int

    def directory(self, out: Path) -> Path:
        return out / f"tree{self.tree}" / self.planner / f"run_{self.run:02d}"


def row_args(spec: Any) -> dict | None:
    """The worker's `row` argument of a spec: {"trees", "seed"} for a row run (RowSpec), None for one tree."""
    return {"trees": spec.trees, "seed": spec.seed} if hasattr(spec, "trees") else None
