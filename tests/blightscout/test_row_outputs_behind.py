"""A row tree whose outputs are written behind the next tree (RowRun._outputs_then_commit) is committed to
row.jsonl only once they are complete: not while a stop left some of its plots out (run.json loop_ended kept)."""
from __future__ import annotations

import json
from types import SimpleNamespace

from blightscout.config import load_config
from blightscout.row import RowJournal, RowRun
from pipeline.row.stops import RowPlan, TreeStop


def _tree_records(row_dir):
    return [r for r in RowJournal(row_dir).records() if r.get("event") == "tree"]


def test_a_tree_is_committed_once_its_outputs_behind_are_complete(tmp_path):
    plan = RowPlan("row", "right", 1.0, (TreeStop("T01", 0.0, ""),))
    run = RowRun(load_config(None, {}), tmp_path, plan, 2, progress=False)
    run.owner = SimpleNamespace(update=lambda **kw: None)
    tree_dir = tmp_path / "trees" / "T01"
    tree_dir.mkdir(parents=True)

    def outputs(**status):     # what OutputsBehind.write leaves in the tree's run.json
        return SimpleNamespace(write=lambda: (tree_dir / "run.json").write_text(json.dumps(
            {"state": "completed", "reason": "view budget of 2 reached", "next_viewpoint": 2, **status})))

    cut = outputs(loop_ended={"state": "completed"}, plots_skipped=["metrics.png"])
    run._outputs_then_commit(0, plan.trees[0], tree_dir, {}, 0.0, {}, cut)
    assert _tree_records(tmp_path) == []          # the resume draws the plots, then commits it
    run._outputs_then_commit(0, plan.trees[0], tree_dir, {}, 0.0, {}, outputs(loop_ended=None, plots_skipped=[]))
    (rec,) = _tree_records(tmp_path)
    assert rec["tree_id"] == "T01" and rec["state"] == "completed" and rec["views"] == 2
    assert "outputs_wall_s" in rec["seconds"] and rec["seconds"]["robot_s"] >= 0
