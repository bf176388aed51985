"""SIMULATED row evaluation: the paired per-tree F1 loss and its bootstrap interval, revisit scoring against
the markers, the per-stop re-localization perturbation."""
import numpy as np
import pytest

from pipeline.row.compare import compare_visits
from pipeline.row.evaluation import f1_pair, loss_summary, perturb_stops, pooled_loss, score_changes, tree_units
from pipeline.row.rowmap import RowMarker, RowSymptom

MARKERS = [RowMarker("T1", k, k % 2, (0.1 * k, 0.0, 1.0)) for k in range(6)]


def sym(cls, p, stop="T1", gt=""):
    return RowSymptom(cls, tuple(float(v) for v in p), 0.7, 3, stop, 1, "T1", gt)


def test_paired_loss_of_a_tree():
    alone = [sym(m.class_id, m.position_m) for m in MARKERS]                       # all six found
    row = [sym(m.class_id, m.position_m) for m in MARKERS[:4]] + [sym(0, (0.05, 0.3, 1.0))]   # 4 and one false
    u = tree_units(row, alone, MARKERS, 0.03)
    f_row, f_alone = f1_pair(u)
    assert f_alone == 1.0
    # crooks (0, 2, 4): 2 found + 1 false -> 2*2/(3+2+1); cankers (1, 3, 5): 2 of 3 -> 2*2/(3+2)
    assert f_row == pytest.approx((4 / 6 + 4 / 5) / 2)
    s = loss_summary({"T1": u, "T2": tree_units(alone, alone, MARKERS, 0.03)}, n_boot=300)
    assert s.worst_tree == "T1" and s.worst == pytest.approx(1 - f_row) and s.mean == pytest.approx(s.worst / 2)
    lo, hi = s.worst_ci
    assert lo <= s.worst <= hi and hi > lo
    assert s.per_tree["T2"][2] == 0.0 and s.per_tree["T2"][3] == (0.0, 0.0)   # identical runs: no loss, ever


def test_pooled_loss_averages_each_trees_draws():
    alone = [sym(m.class_id, m.position_m) for m in MARKERS]
    worse = tree_units([sym(m.class_id, m.position_m) for m in MARKERS[:4]], alone, MARKERS, 0.03)
    same = tree_units(alone, alone, MARKERS, 0.03)
    better = tree_units(alone, [sym(m.class_id, m.position_m) for m in MARKERS[:4]], MARKERS, 0.03)
    one = np.subtract(*f1_pair(worse)[::-1])
    s = pooled_loss({"T1@0": worse, "T1@1": same, "T2@0": better, "T2@1": same}, n_boot=200)
    assert s.per_tree["T1"][0] == 2 and s.per_tree["T1"][2] == pytest.approx(one / 2)
    assert s.per_tree["T2"][2] == pytest.approx(-one / 2) and s.worst_tree == "T1"
    assert s.mean == pytest.approx(0.0) and s.mean_ci[0] < 0 < s.mean_ci[1]


def test_revisit_scoring_against_the_markers():
    before = [sym(0, (0, 0, 1), gt="T1/0"), sym(0, (1, 0, 1), gt="T1/1"), sym(0, (2, 0, 1), gt="T1/2")]
    now = [sym(0, (0.01, 0, 1), gt="T1/0"), sym(0, (2.01, 0, 1), gt="T1/2"), sym(0, (3, 0, 1), gt="T1/3"),
           sym(0, (4, 0, 1))]                                           # an unlabelled false detection: unscored
    sc = score_changes(compare_visits(before, now, extra_sigma_m=0.02), before, now)
    assert sc.counts == {"new": (1, 1, 1), "gone": (1, 1, 1), "persisting": (2, 2, 2)}
    assert (sc.correct, sc.labelled, sc.share_correct) == (6, 6, 1.0)
    swapped = [sym(0, (0.04, 0, 1), gt="T1/2")]                         # the wrong partner
    sc = score_changes(compare_visits(before[:1], swapped, extra_sigma_m=0.02), before[:1], swapped)
    assert sc.counts["persisting"] == (0, 1, 0) and sc.share_correct == 0.0


def test_perturbation_moves_each_stop_rigidly():
    syms = [sym(0, (0.1, -0.9, 1.0), stop="A"), sym(1, (0.3, -1.1, 0.5), stop="A"), sym(0, (1.0, -1, 1), stop="B")]
    got = perturb_stops(syms, {"A": (0.0, 0.0), "B": (1.0, 0.0)}, 0.02, np.random.default_rng(1))
    d = [np.subtract(g.position_m, s.position_m) for g, s in zip(got, syms)]
    assert np.allclose(d[0], d[1]) and not np.allclose(d[0], d[2]) and all(v[2] == 0 for v in d)
    rms = np.sqrt(np.mean([np.sum(np.square(np.subtract(g.position_m, s.position_m)[:2]))
                           for s in syms[:1] for g in (perturb_stops(syms, {"A": (0, 0)}, 0.02,
                                                                      np.random.default_rng(k))[0]
                                                       for k in range(400))]))
    assert rms == pytest.approx(0.02, rel=0.15)
