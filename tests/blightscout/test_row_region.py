"""A row tree's planner gains only in its own part of its box: RowRun.own_region (between the half-way planes to
the neighbours' trunks, in the stop's footprint frame) and the tree's config that carries it to the planner."""
from __future__ import annotations

import tomllib

import numpy as np
import pytest

from blightscout.config import load_config
from blightscout.config_loader import to_toml
from blightscout.row import RowRun, _tree_config
from pipeline.row.frame import Pose2
from pipeline.row.stops import RowPlan, TreeStop


@pytest.fixture(scope="module")
def cfg():
    return load_config(None, {})


def _run(cfg, tmp_path, gain_region=None):
    plan = RowPlan("row", "right", 1.0, (TreeStop("T01", 0.0, ""), TreeStop("T02", 0.9, ""),
                                         TreeStop("T03", 2.1, "")))
    return RowRun(cfg, tmp_path, plan, 4, progress=False, gain_region=gain_region)


def test_own_region_is_cut_at_the_half_way_planes_in_the_stop_frame(cfg, tmp_path):
    run = _run(cfg, tmp_path)
    assert run.gain_region == "tree"
    for k, (x_lo, x_hi) in enumerate([(-0.55, 0.45), (-0.45, 0.55), (-0.55, 0.55)]):   # trunk-relative
        # (the box is +-0.55 m: T02's plane to T03 at +0.6 and T03's at -0.6 lie outside it)
        stop = run.stop_of(k)
        lo, hi = run.own_region(k, stop)
        box_lo, box_hi = run.roi_of(k)
        # the stop of a tree on the right faces along the row: footprint x = row x - the stop's x
        trunk_fp = stop.inverse().apply(np.array(run.plan.trees[k].trunk_row_xy))
        np.testing.assert_allclose([lo[0] - trunk_fp[0], hi[0] - trunk_fp[0]], [x_lo, x_hi], atol=1e-9)
        np.testing.assert_allclose([hi[2] - lo[2]], [box_hi[2] - box_lo[2]])
    # re-localized 3 cm further along: the planes stay where the trunks are, 3 cm back in the footprint frame
    s = run.stop_of(1)
    lo2, _ = run.own_region(1, Pose2(s.x + 0.03, s.y, s.yaw))
    assert lo2[0] == pytest.approx(run.own_region(1, s)[0][0] - 0.03)


def test_the_region_reaches_the_tree_config_and_its_toml(cfg, tmp_path):
    run = _run(cfg, tmp_path)
    region = run.own_region(1, run.stop_of(1))
    tcfg = _tree_config(cfg, 4, "tcp/127.0.0.1:1", "T02", region)
    np.testing.assert_allclose(tcfg.planning.gain.region_min_m, region[0])
    again = load_config(None, {"planning": tomllib.loads(to_toml(tcfg.sections["planning"]))})
    np.testing.assert_allclose(again.planning.gain.region_max_m, region[1])
    plain = _tree_config(cfg, 4, "tcp/127.0.0.1:1", "T02")
    assert plain.planning.gain.region_min_m is None
    assert plain.planning.selection.min_information_gain == cfg.planning.selection.min_information_gain == 1.0
    # TREE_STOP "budget" (the row's default): the paper's absolute gain threshold off for the row's trees
    assert run.tree_stop == "budget"
    assert _tree_config(cfg, 4, "tcp/127.0.0.1:1", "T02", paper_stop=False).planning.selection.min_information_gain == 0.0
    with pytest.raises(ValueError, match="gain_region"):
        _run(cfg, tmp_path, "row")
    with pytest.raises(ValueError, match="tree_stop"):
        RowRun(cfg, tmp_path, run.plan, 4, progress=False, tree_stop="never")
