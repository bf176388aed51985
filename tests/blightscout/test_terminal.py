"""The operator's terminal: a line per viewpoint on any output, warnings and faults as they happen, a
progress line that fits 80 columns, the dry run's planned views as a table."""
from __future__ import annotations

import csv
import io
import logging
from types import SimpleNamespace

import numpy as np

from blightscout.terminal import (PLANNED_VIEW_COLUMNS, OperatorTerminal, planned_views, planned_views_table,
                                  view_line, write_planned_views)


def _rec(k, reason="semantic: best-utility feasible candidate (rank 0 of 593, source cap, gain 6.600)", **kw):
    T = np.eye(4)
    T[:3, 3] = (0.41, -0.52, 0.93 + 0.01 * k)
    T[:3, 2] = (0.0, -1.0, 0.0)
    base = dict(viewpoint=k, coverage=0.1 + 0.02 * k, n_detections=k % 3, mean_f1=0.25 + 0.01 * k,
                timings_s={"capture": 0.2, "planning": 1.1, "motion": 0.5}, planner_reason=reason,
                next_T_map_cam=T, next_q=np.radians([0, -45, -45, 0, 0, 90]), next_gain=6.6, next_motion_s=1.23,
                next_feasible=True, next_check="dry run: within limits, not executed")
    base.update(kw)
    return SimpleNamespace(**base)


def test_a_line_per_viewpoint_when_not_a_terminal():
    out = io.StringIO()
    with OperatorTerminal(30, title="blightscout inspect: semantic planner", stream=out) as term:
        for k in range(3):
            term.view_done(_rec(k))
    lines = out.getvalue().splitlines()
    assert lines[0] == "blightscout inspect: semantic planner"
    assert lines[1] == ("viewpoint 1/30: 1.8 s, coverage 10.0 %, 0 detections, F1 0.25; next: semantic: "
                        "best-utility feasible candidate (rank 0 of 593, source cap, gain 6.600)")
    assert lines[3].startswith("viewpoint 3/30: 1.8 s, coverage 14.0 %, 2 detections, F1 0.27")
    assert len(lines) == 4 and "\x1b" not in out.getvalue(), "plain text, no terminal codes"


def test_warnings_and_faults_are_printed_as_they_happen_and_kept():
    out = io.StringIO()
    with OperatorTerminal(5, stream=out) as term:
        logging.getLogger("pipeline.inspection").warning("capture request failed (attempt 1): Timeout")
        assert out.getvalue() == "warning: capture request failed (attempt 1): Timeout\n", "printed at once"
        logging.getLogger("pipeline.inspection").error("arm fault on the way to viewpoint 2: C31; the arm holds")
        logging.getLogger("pipeline.inspection").info("not for the operator")
    assert out.getvalue().splitlines()[1] == "FAULT: arm fault on the way to viewpoint 2: C31; the arm holds"
    assert len(term.events) == 2 and term.events[1].endswith("FAULT: arm fault on the way to viewpoint 2: C31; "
                                                              "the arm holds")
    logging.getLogger("pipeline.inspection").warning("after the run")
    assert "after the run" not in out.getvalue(), "the handler is removed at the end"


def test_the_plain_console_handler_does_not_print_them_twice(capsys):
    root = logging.getLogger()
    h = logging.StreamHandler(__import__("sys").stderr)
    root.addHandler(h)
    try:
        with OperatorTerminal(5, stream=io.StringIO()):
            logging.getLogger("drivers").warning("shown by the display only")
        logging.getLogger("drivers").warning("shown by the handler again")
    finally:
        root.removeHandler(h)
    err = capsys.readouterr().err
    assert "shown by the display only" not in err and "shown by the handler again" in err
    root.addHandler(h)
    try:
        with OperatorTerminal(5, quiet=True) as quiet:
            logging.getLogger("drivers").warning("a quiet display leaves it to the handler")
    finally:
        root.removeHandler(h)
    assert "a quiet display leaves it to the handler" in capsys.readouterr().err and len(quiet.events) == 1


def test_progress_line_fits_80_columns():
    out = io.StringIO()
    with OperatorTerminal(30, stream=out, interactive=True, width=80) as term:
        term.status("compiling map kernels, once: about 30 s")
        for k in range(12):
            term.view_done(_rec(k, n_detections=12, coverage=1.0))
    text = out.getvalue()
    import re

    plain = re.sub(r"\x1b\[[0-9;?]*[A-Za-z]", "", text)
    bar_lines = [ln for ln in re.split(r"[\r\n]", plain) if "viewpoint 12/30" in ln and "━" in ln]
    assert bar_lines, plain[-500:]
    assert all(len(ln.rstrip()) <= 80 for ln in re.split(r"[\r\n]", plain)), \
        max(re.split(r"[\r\n]", plain), key=len)
    assert "\u2026" not in plain and "cov 100.0 %" in bar_lines[-1] and "det 12" in bar_lines[-1]


def test_view_line_without_ground_truth_or_plan():
    rec = _rec(29, reason="", mean_f1=None, n_detections=1)
    assert view_line(rec, 30) == "viewpoint 30/30: 1.8 s, coverage 68.0 %, 1 detection"


def test_planned_views_table_and_csv(tmp_path):
    recs = [_rec(0), _rec(1, next_feasible=False, next_check="dry run: joint 2 over its velocity limit"),
            _rec(2, next_T_map_cam=None)]
    rows = planned_views(recs)
    assert [r["viewpoint"] for r in rows] == ["2", "3"] and rows[1]["feasible"] == "no"
    assert rows[0]["x_m"] == "0.410" and rows[0]["axis_y"] == "-1.000" and rows[0]["q2_deg"] == "-45.0"
    table = planned_views_table(rows)
    assert all(len(line) <= 80 for line in table.splitlines())
    assert "0.410" in table and "6.600" in table and "1.2 s" in table and table.splitlines()[-1].endswith("no")
    write_planned_views(rows, tmp_path / "planned_views.csv")
    back = list(csv.DictReader(open(tmp_path / "planned_views.csv")))
    assert list(back[0]) == PLANNED_VIEW_COLUMNS and back[1]["check"].endswith("velocity limit")
