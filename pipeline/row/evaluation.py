"""SIMULATED evaluation of a row against its ground truth (what `python -m benchmarks row` prints):

- the per-tree F1 loss of the row vs the same tree inspected alone, paired: both runs' symptoms are scored
  against the tree's own markers with the strict one-to-one matching within `radius_m` (per class; F1 the
  mean over the classes present in the markers or the symptoms, as pipeline/row/rowmap.py score_tree), and
  the 95 % interval is a paired bootstrap over the tree's "units": each marker (found in the row? found
  alone?) and each false detection of either run, resampled together so that both F1s move with the same
  markers; over several trees, the worst and the mean loss are taken per resample (trees fixed);
- revisit matching: each SIMULATED-labelled symptom's status in changes.csv (persisting with the symptom of
  the same marker / new / gone) against the truth (its marker found in both visits / only now / only
  before), precision and recall per status and the share of labelled symptoms whose status is right;
- `perturb_stops`: a re-localization error of a given size applied to a visit's symptoms, each stop's
  symptoms moved together (the map of a tree moves rigidly with its stop's pose error).

Positions: row frame, metres.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from pipeline.row.rowmap import RowMarker, RowSymptom, label_with_gt


@dataclass(frozen=True)
class Units:
    """One tree's scoring units: per marker (class, found in the row, found alone), and the false detections
    (class) of the row and of the tree alone."""

    markers: np.ndarray        # (m, 3) int: class, row TP 0/1, alone TP 0/1
    row_fp: np.ndarray         # (a,) class
    alone_fp: np.ndarray       # (b,) class


def tree_units(row: list[RowSymptom], alone: list[RowSymptom], markers: list[RowMarker], radius_m: float) -> Units:
    """The units of one tree: `row` = the row map's symptoms assigned to the tree, `alone` = the tree alone's
    symptoms (row frame), `markers` = the tree's markers."""
    r = label_with_gt(row, markers, radius_m)
    a = label_with_gt(alone, markers, radius_m)
    found_r, found_a = {s.gt for s in r if s.gt}, {s.gt for s in a if s.gt}
    m = np.array([[mk.class_id, mk.key in found_r, mk.key in found_a] for mk in markers], dtype=np.int64).reshape(-1, 3)
    return Units(m, np.array([s.class_id for s in r if not s.gt], dtype=np.int64),
                 np.array([s.class_id for s in a if not s.gt], dtype=np.int64))


def _mean_f1(cls: np.ndarray, tp: np.ndarray, fp_cls: np.ndarray) -> float:
    f1s = []
    for c in np.union1d(cls, fp_cls):
        n_m = int(np.sum(cls == c))
        t = int(np.sum(tp[cls == c]))
        fp = int(np.sum(fp_cls == c))
        f1s.append(2.0 * t / (n_m + t + fp) if n_m + t + fp else 0.0)
    return float(np.mean(f1s)) if f1s else 1.0


def f1_pair(u: Units) -> tuple[float, float]:
    """(F1 in the row, F1 alone) of one tree's units."""
    return (_mean_f1(u.markers[:, 0], u.markers[:, 1], u.row_fp), _mean_f1(u.markers[:, 0], u.markers[:, 2], u.alone_fp))


def _resample(u: Units, rng: np.random.Generator) -> Units:
    n_m, n_r, n = len(u.markers), len(u.row_fp), len(u.markers) + len(u.row_fp) + len(u.alone_fp)
    if n == 0:
        return u
    k = rng.integers(0, n, n)
    return Units(u.markers[k[k < n_m]], u.row_fp[k[(k >= n_m) & (k < n_m + n_r)] - n_m],
                 u.alone_fp[k[k >= n_m + n_r] - n_m - n_r])


@dataclass(frozen=True)
class LossSummary:
    """Per tree: (F1 row, F1 alone, loss = alone - row, 95 % interval of the loss); worst and mean loss over
    the trees with their 95 % intervals (paired bootstrap, trees fixed)."""

    per_tree: dict[str, tuple[float, float, float, tuple[float, float]]]
    worst: float
    worst_tree: str
    worst_ci: tuple[float, float]
    mean: float
    mean_ci: tuple[float, float]


def loss_summary(units: dict[str, Units], n_boot: int = 2000, seed: int = 0) -> LossSummary:
    """The paired F1 loss of every tree and its worst and mean (module docstring)."""
    rng = np.random.default_rng(seed)
    ids = list(units)
    point = {t: f1_pair(units[t]) for t in ids}
    loss = {t: point[t][1] - point[t][0] for t in ids}
    boot = np.empty((n_boot, len(ids)))
    for b in range(n_boot):
        for j, t in enumerate(ids):
            r, a = f1_pair(_resample(units[t], rng))
            boot[b, j] = a - r

    def ci(x) -> tuple[float, float]:
        return (float(np.percentile(x, 2.5)), float(np.percentile(x, 97.5)))

    worst_tree = max(ids, key=lambda t: loss[t])
    return LossSummary({t: (*point[t], loss[t], ci(boot[:, j])) for j, t in enumerate(ids)}, loss[worst_tree],
                       worst_tree, ci(boot.max(axis=1)), float(np.mean(list(loss.values()))), ci(boot.mean(axis=1)))


def pooled_loss(units: dict[str, Units], n_boot: int = 2000, seed: int = 0) -> LossSummary:
    """The paired F1 loss per tree pooled over several draws of it: `units` keyed "TREE@k" (tree TREE in the
    k-th kept row, each row paired with its own tree-alone run; a key without "@" is its own tree). Per tree,
    the mean over its draws of (F1 alone - F1 row), its 95 % interval by resampling each draw's units (paired
    bootstrap, as loss_summary); the worst and the mean over the trees with theirs (trees fixed)."""
    rng = np.random.default_rng(seed)
    keys = list(units)
    tree_of = {k: k.split("@")[0] for k in keys}
    trees = list(dict.fromkeys(tree_of.values()))
    point = {t: float(np.mean([np.subtract(*f1_pair(units[k])[::-1]) for k in keys if tree_of[k] == t]))
             for t in trees}
    boot = np.empty((n_boot, len(trees)))
    for b in range(n_boot):
        per = {t: [] for t in trees}
        for k in keys:
            r, a = f1_pair(_resample(units[k], rng))
            per[tree_of[k]].append(a - r)
        boot[b] = [np.mean(per[t]) for t in trees]

    def ci(x) -> tuple[float, float]:
        return (float(np.percentile(x, 2.5)), float(np.percentile(x, 97.5)))

    n = {t: sum(1 for k in keys if tree_of[k] == t) for t in trees}
    worst = max(trees, key=lambda t: point[t])
    return LossSummary({t: (float(n[t]), float("nan"), point[t], ci(boot[:, j])) for j, t in enumerate(trees)},
                       point[worst], worst, ci(boot.max(axis=1)), float(np.mean(list(point.values()))),
                       ci(boot.mean(axis=1)))


@dataclass(frozen=True)
class ChangeScore:
    """Revisit matching vs SIMULATED truth over labelled symptoms: per status (new, gone, persisting)
    (correct, predicted, true) counts; `correct` / `labelled`: labelled symptoms of both visits whose status
    (and, persisting, partner) is right."""

    counts: dict[str, tuple[int, int, int]]
    correct: int
    labelled: int

    def precision(self, status: str) -> float | None:
        c, p, _ = self.counts[status]
        return c / p if p else None

    def recall(self, status: str) -> float | None:
        c, _, t = self.counts[status]
        return c / t if t else None

    @property
    def share_correct(self) -> float | None:
        return self.correct / self.labelled if self.labelled else None


def score_changes(changes, before: list[RowSymptom], now: list[RowSymptom]) -> ChangeScore:
    """Score compare_visits' `changes` of `before` -> `now` (both labelled with their SIMULATED markers)."""
    B, N = {s.gt for s in before if s.gt}, {s.gt for s in now if s.gt}
    counts = {"new": [0, 0, len(N - B)], "gone": [0, 0, len(B - N)], "persisting": [0, 0, len(B & N)]}
    correct = 0
    for ch in changes:
        g_now = ch.now.gt if ch.now is not None else ""
        g_bef = ch.before.gt if ch.before is not None else ""
        if not (g_now or g_bef):
            continue            # a false detection on both sides: no truth to score against
        ok = {"persisting": bool(g_now) and g_now == g_bef, "new": bool(g_now) and g_now not in B,
              "gone": bool(g_bef) and g_bef not in N}[ch.status]
        counts[ch.status][0] += ok
        counts[ch.status][1] += 1
        if ok:
            correct += 2 if ch.status == "persisting" else 1    # a right pair: both its symptoms are right
    labelled = sum(1 for s in before if s.gt) + sum(1 for s in now if s.gt)
    return ChangeScore({k: tuple(v) for k, v in counts.items()}, correct, labelled)


def perturb_stops(symptoms: list[RowSymptom], stops: dict[str, tuple[float, float]], error_m: float,
                  rng: np.random.Generator, yaw_sigma_rad: float = 0.0) -> list[RowSymptom]:
    """`symptoms` with a SIMULATED re-localization error per stop: each stop's planar offset drawn with rms
    `error_m` (N(0, error_m / sqrt 2) per axis) and a heading error N(0, yaw_sigma_rad) about the stop's base
    position `stops[stop]` (row frame x, y); a symptom moves with the stop whose map it came from (`stop`)."""
    offs = {k: (rng.normal(0, error_m / np.sqrt(2), 2), rng.normal(0, yaw_sigma_rad)) for k in sorted(stops)}
    out = []
    for s in symptoms:
        d, yaw = offs.get(s.stop, (np.zeros(2), 0.0))
        b = np.asarray(stops.get(s.stop, (0.0, 0.0)), dtype=np.float64)
        p = np.asarray(s.position_m, dtype=np.float64)
        c, sn = np.cos(yaw), np.sin(yaw)
        rel = p[:2] - b
        xy = b + np.array([c * rel[0] - sn * rel[1], sn * rel[0] + c * rel[1]]) + d
        out.append(replace(s, position_m=(float(xy[0]), float(xy[1]), float(p[2]))))
    return out


__all__ = ["ChangeScore", "LossSummary", "Units", "f1_pair", "loss_summary", "perturb_stops", "pooled_loss", "score_changes",
           "tree_units"]
