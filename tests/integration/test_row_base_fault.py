"""A base fault holds the row: the SIMULATED Husky's e-stop engaged on the way to tree 2 ends the row as a
fault before tree 2 is inspected (nothing of it committed); the resumed row drives there and finishes."""
from __future__ import annotations

import json

from blightscout.config import load_config
from blightscout.row import RowRun, default_plan


def _cfg(tmp_path):
    from tests.conftest import free_port

    return load_config(None, {
        "run": {"viewpoints": 1, "record": False, "output_dir": str(tmp_path)},
        "sim": {"width": 160, "height": 120}, "drivers": {"arm": "simulated"},
        "workspace": {"n_samples": 20000}, "bus": {"hub": f"tcp/127.0.0.1:{free_port()}"},
        "mobile_base": {"kind": "fake", "odom_timeout_s": 3.0, "estop_timeout_s": 3.0,
                        "fake": {"odom_scale_error": 0.05}}})


class EStopBeforeTree2(RowRun):
    def _stow(self, why):
        t = super()._stow(why)
        if why == "T02":
            self.drivers.base_device.fake.control(estop=True)   # SIMULATED: the operator hits the e-stop
        return t


def test_a_base_fault_holds_the_row_and_resume_finishes_it(tmp_path):
    cfg = _cfg(tmp_path)
    plan = default_plan(2, 0)
    row_dir = tmp_path / "row"
    row_dir.mkdir()
    res = EStopBeforeTree2(cfg, row_dir, plan, 1, progress=False).run()
    assert res.state == "fault" and res.trees_done == 1, res
    assert "EMERGENCY_STOP" in res.reason or "e-stop" in res.reason.lower(), res.reason
    recs = [json.loads(x) for x in (row_dir / "row.jsonl").read_text().splitlines()]
    # tree 1 is committed once its outputs, written behind the stow and drive to tree 2, are complete: before
    # or after the hold; the row ends only after it (trees_done 1)
    events = [r["event"] for r in recs]
    assert events[:2] == ["segment", "stop"] and sorted(events[2:]) == ["hold", "tree"], events
    assert not (row_dir / "trees" / "T02").exists()
    st = json.loads((row_dir / "run.json").read_text())
    assert st["state"] == "fault" and st["next_tree"] == 1
    res = RowRun(cfg, row_dir, plan, 1, resume=True, progress=False).run()
    assert res.state == "completed" and res.trees_done == 2, res
    trees = (row_dir / "trees.csv").read_text().splitlines()
    assert len(trees) == 3 and all(",completed," in line for line in trees[1:])
