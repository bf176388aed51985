"""The experiment's statistics: mean, sample standard deviation and a Student-t 95 % confidence interval of a
set of per-run values, and the same for paired differences between two planners on the same (tree, seed).

Runs are treated as independent draws: one value per (tree, seed) run, all trees pooled, so the spread between
trees is part of the interval (the paper's own table averages per-tree means instead; blightscout/experiment.py
keeps that table too). The t quantile comes from scipy (already a dependency: planners, mapping).
"""
from __future__ import annotations

import math
from collections.abc import Hashable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats

CONFIDENCE = 0.95
CI_METHOD = ("Student t-interval at 95 %: mean ± t(0.975, n-1) · s / √n, s the sample standard deviation "
             "(n-1); one value per (tree, seed) run, all trees pooled, runs taken as independent")


@dataclass(frozen=True)
class Interval:
    """n values summarised: mean, sample std (ddof 1; NaN for n < 2) and the t-interval [low, high] of the mean
    (NaN for n < 2: one value says nothing about the spread)."""

    n: int
    mean: float
    std: float
    low: float
    high: float

    def as_dict(self) -> dict:
        """For JSON: NaN becomes None (JSON has no NaN)."""
        return {k: (None if isinstance(v, float) and math.isnan(v) else v)
                for k, v in (("n", self.n), ("mean", self.mean), ("std", self.std),
                             ("ci_low", self.low), ("ci_high", self.high))}


def t_quantile(df: int, confidence: float = CONFIDENCE) -> float:
    """The two-sided Student-t quantile t((1 + confidence) / 2, df)."""
    return float(stats.t.ppf((1.0 + confidence) / 2.0, df))


def t_interval(values: Sequence[float] | np.ndarray, confidence: float = CONFIDENCE) -> Interval:
    """Mean, sample std and t-interval of the finite values (NaN, e.g. a run without the paper's coverage
    column, is left out and not counted in n)."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    n = int(v.size)
    if n == 0:
        return Interval(0, math.nan, math.nan, math.nan, math.nan)
    mean = float(np.mean(v))
    if n < 2:
        return Interval(1, mean, math.nan, math.nan, math.nan)
    std = float(np.std(v, ddof=1))
    half = t_quantile(n - 1, confidence) * std / math.sqrt(n)
    return Interval(n, mean, std, mean - half, mean + half)


@dataclass(frozen=True)
class Paired:
    """`planner` minus `reference` on the keys both have.

    Fields:
        keys: the common keys ((tree, seed)), sorted.
        differences: planner - reference per key, in the order of `keys`.
        difference: their Interval.
        reference_mean: the reference's mean over the same keys (the base of a relative difference).
    """

    keys: tuple
    differences: tuple[float, ...]
    difference: Interval
    reference_mean: float

    def relative_percent(self) -> tuple[float, float, float]:
        """(mean, low, high) of 100 · difference / reference_mean: the interval of the difference scaled by the
        reference's mean over the same pairs, which is taken as fixed (its own uncertainty is not in it)."""
        r = self.reference_mean
        if not math.isfinite(r) or r == 0:
            return math.nan, math.nan, math.nan
        d = self.difference
        return 100 * d.mean / r, 100 * d.low / r, 100 * d.high / r


def paired_difference(planner: Mapping[Hashable, float], reference: Mapping[Hashable, float],
                      confidence: float = CONFIDENCE) -> Paired:
    """Paired differences planner[k] - reference[k] over the keys both hold with finite values, and their
    t-interval."""
    keys = tuple(sorted(k for k in planner.keys() & reference.keys()
                        if math.isfinite(planner[k]) and math.isfinite(reference[k])))
    diffs = tuple(float(planner[k]) - float(reference[k]) for k in keys)
    ref_mean = float(np.mean([reference[k] for k in keys])) if keys else math.nan
    return Paired(keys, diffs, t_interval(diffs, confidence), ref_mean)
