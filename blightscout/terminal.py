"""What the operator sees while `blightscout inspect` runs.

- One line per viewpoint, on every output (a terminal, a log file, CI):
  `viewpoint 3/30: 2.1 s, coverage 27.1 %, 4 detections, F1 0.41; next: semantic: best-utility ...`
- Warnings and faults as they happen, on every output: every WARNING or worse log record of the process (the
  inspection loop's bus-log warnings, the drivers' faults...) is printed as one `warning:` / `FAULT:` line and
  kept for the report. While this display is active it replaces the plain logging handler's copy of them.
- On a terminal, a progress line under them that fits the terminal (80 columns included):
  `viewpoint 12/30 ━━━━━━━━━━━━━━━━━━━━ cov 27.1 %  F1 0.413  det 4  0:01:23`
- Announcements (`note`), e.g. "compiling map kernels, once: about 30 s".
- A dry run's planned views as a table (`planned_views_table`), also written to planned_views.csv.
"""
from __future__ import annotations

import csv
import logging
import sys
import time
from pathlib import Path
from typing import Any, TextIO

import numpy as np


class _EventHandler(logging.Handler):
    def __init__(self, terminal: "OperatorTerminal"):
        super().__init__(logging.WARNING)
        self.terminal = terminal

    def emit(self, record: logging.LogRecord) -> None:
        try:
            self.terminal.event(record.levelno, record.getMessage())
        except Exception:  # noqa: BLE001 - a display problem must never break the run
            self.handleError(record)


class _DropWarnings(logging.Filter):
    """On the plain console handlers while the display is active: it prints those records itself."""

    def filter(self, record: logging.LogRecord) -> bool:
        return record.levelno < logging.WARNING


class OperatorTerminal:
    """The display of one run (see the module docstring). Use as a context manager.

    total: the view budget; title: printed once at the start; interactive: draw the progress line (default:
    when `stream` is a terminal); quiet: print nothing (experiment workers), still collect events; stream:
    where to write (default sys.stdout); width: columns (default: the terminal's)."""

    def __init__(self, total: int, title: str = "", interactive: bool | None = None, quiet: bool = False,
                 stream: TextIO | None = None, width: int | None = None):
        self.total = total
        self.title = title
        self.stream = stream or sys.stdout
        self.quiet = quiet
        self.interactive = (not quiet) and (self.stream.isatty() if interactive is None else interactive)
        self.width = width
        self.events: list[str] = []
        self.t0 = time.monotonic()
        self._handler: _EventHandler | None = None
        self._filtered: list[logging.Handler] = []
        self._filter = _DropWarnings()
        self._console = None
        self._progress = None
        self._task = None

    # ---- lifecycle ------------------------------------------------------------------------------------
    def __enter__(self) -> "OperatorTerminal":
        root = logging.getLogger()
        self._handler = _EventHandler(self)
        root.addHandler(self._handler)
        for h in ([] if self.quiet else root.handlers):   # quiet: the console handlers keep printing them
            if h is not self._handler and isinstance(h, logging.StreamHandler) and \
                    getattr(h, "stream", None) in (sys.stderr, sys.stdout, sys.__stderr__, sys.__stdout__):
                h.addFilter(self._filter)
                self._filtered.append(h)
        if not self.quiet:
            from rich.console import Console

            self._console = Console(file=self.stream, width=self.width, force_terminal=self.interactive or None,
                                    highlight=False, soft_wrap=not self.interactive)
            if self.title:
                self._print(self.title)
            if self.interactive:
                self._start_progress()
        return self

    def __exit__(self, *exc: object) -> None:
        if self._progress is not None:
            self._progress.stop()
            self._progress = None
        root = logging.getLogger()
        if self._handler is not None:
            root.removeHandler(self._handler)
            self._handler = None
        for h in self._filtered:
            h.removeFilter(self._filter)
        self._filtered = []

    def _start_progress(self) -> None:
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

        width = self._console.width
        # "viewpoint 12/30 " (16) + bar + " cov 100.0 %  F1 0.413  det 12 " (31) + "0:01:23" (7) + spaces
        bar = max(5, min(40, width - 58))
        self._progress = Progress(
            TextColumn("viewpoint {task.completed}/{task.total}"), BarColumn(bar_width=bar),
            TextColumn("{task.fields[info]}"), TimeElapsedColumn(),
            console=self._console, transient=False, redirect_stdout=False, redirect_stderr=False)
        self._task = self._progress.add_task("", total=self.total, info="starting")
        self._progress.start()

    # ---- output ----------------------------------------------------------------------------------------
    def _print(self, text: str) -> None:
        if self._console is None:
            return
        if self._progress is not None:
            self._progress.console.print(text, markup=False, highlight=False, overflow="fold")
        else:
            self._console.print(text, markup=False, highlight=False, soft_wrap=True)
        if not self.interactive:
            self.stream.flush()

    def note(self, text: str) -> None:
        """An announcement line (printed as it happens)."""
        self._print(text)

    def status(self, text: str) -> None:
        """What the run is doing now, on the progress line (a terminal only)."""
        if self._progress is not None:
            self._progress.update(self._task, info=text[:30])

    def event(self, level: int, text: str) -> None:
        """A warning (level WARNING) or fault (ERROR or worse): printed at once, kept for the report."""
        tag = "FAULT" if level >= logging.ERROR else "warning"
        stamp = f"{time.monotonic() - self.t0:6.1f} s"
        self.events.append(f"{stamp}: {tag}: {text}")
        self._print(f"{tag}: {text}")

    def view_done(self, rec: Any) -> None:
        """The line of one finished viewpoint (an inspection.ViewRecord) and the progress line."""
        line = view_line(rec, self.total)
        self._print(line)
        if self._progress is not None:
            f1 = "" if rec.mean_f1 is None else f"  F1 {rec.mean_f1:.3f}"
            self._progress.update(self._task, completed=rec.viewpoint + 1,
                                  info=f"cov {rec.coverage * 100:5.1f} %{f1}  det {rec.n_detections}")


def view_line(rec: Any, total: int) -> str:
    """`viewpoint 3/30: 2.1 s, coverage 27.1 %, 4 detections, F1 0.41; next: <the planner's choice>`
    (viewpoint numbers count views taken: viewpoint 1 is the start pose, viewpoint 0 of timing.csv)."""
    seconds = sum(rec.timings_s.values()) if rec.timings_s else 0.0
    f1 = "" if rec.mean_f1 is None else f", F1 {rec.mean_f1:.2f}"
    det = f"{rec.n_detections} detection{'s' if rec.n_detections != 1 else ''}"
    nxt = f"; next: {rec.planner_reason}" if rec.planner_reason else ""
    return (f"viewpoint {rec.viewpoint + 1}/{total}: {seconds:.1f} s, coverage {rec.coverage * 100:.1f} %, "
            f"{det}{f1}{nxt}")


# ---------------------------------------------------------------------------------------------- dry run
PLANNED_VIEW_COLUMNS = ["viewpoint", "x_m", "y_m", "z_m", "axis_x", "axis_y", "axis_z", "gain", "motion_s",
                        "feasible", "check", "planner_reason"] + [f"q{i}_deg" for i in range(1, 7)] + ["simulated"]


def planned_views(views: list[Any], simulated: bool = False) -> list[dict[str, str]]:
    """The planned views of a dry run, from the loop's ViewRecords (each names the view it planned next):
    camera position and optical axis (map frame), the planner's gain, the motion's duration and the check.
    Views are counted as on the terminal, from 1 = the start pose (timing.csv's viewpoint 0)."""
    rows = []
    for rec in views:
        T = getattr(rec, "next_T_map_cam", None)
        if T is None:
            continue
        T = np.asarray(T)
        q = getattr(rec, "next_q", None)
        row = {"viewpoint": str(rec.viewpoint + 2),  # counted as on the terminal: 1 = the start pose
               **{k: f"{v:.3f}" for k, v in zip(("x_m", "y_m", "z_m"), T[:3, 3])},
               **{k: f"{v:.3f}" for k, v in zip(("axis_x", "axis_y", "axis_z"), T[:3, 2])},
               "gain": "" if rec.next_gain is None else f"{rec.next_gain:.3f}",
               "motion_s": "" if rec.next_motion_s is None else f"{rec.next_motion_s:.1f}",
               "feasible": "yes" if rec.next_feasible else "no", "check": rec.next_check,
               "planner_reason": rec.planner_reason}
        for i in range(6):
            row[f"q{i + 1}_deg"] = "" if q is None else f"{np.degrees(q[i]):.1f}"
        row["simulated"] = "true" if simulated else "false"
        rows.append(row)
    return rows


def write_planned_views(rows: list[dict[str, str]], path: Path) -> None:
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=PLANNED_VIEW_COLUMNS)
        w.writeheader()
        for r in rows:
            w.writerow(r)


def planned_views_table(rows: list[dict[str, str]]) -> str:
    """The planned views as a fixed-width text table of at most 80 columns."""
    head = f"{'view':>4}  {'camera x, y, z [m]':<22} {'looks along':<20} {'gain':>6} {'motion':>7}  feasible"
    lines = [head, "-" * len(head)]
    for r in rows:
        pos = f"{r['x_m']:>6}, {r['y_m']:>6}, {r['z_m']:>6}"
        axis = f"{r['axis_x']:>5},{r['axis_y']:>5},{r['axis_z']:>5}"
        motion = f"{r['motion_s']} s" if r["motion_s"] else ""
        lines.append(f"{r['viewpoint']:>4}  {pos:<22} {axis:<20} {r['gain']:>6} {motion:>7}  {r['feasible']}")
    return "\n".join(lines)
