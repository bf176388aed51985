"""How many of a run's plots to draw when the run was interrupted: the plots come last among its outputs (after
the recording, run.json, the CSVs, the map files and report.html's text), and after a stop signal the process
must be gone within seconds, so they are drawn only while a time budget lasts (issue 32).

`PlotBudget(deadline=None)` draws everything (a finished run). With a deadline (time.monotonic() seconds), a
plot is started only if the deadline is not passed and the slowest plot drawn so far would still fit before it;
with `skip` (a threading.Event: a second Ctrl-C) set, nothing more is started. With `stop` (a threading.Event)
and no deadline, every plot is drawn until `stop` is set; from then on the deadline is `stop_budget_s` after the
signal, and its second signal (StopRequest.again) is the `skip` unless one is given (outputs written behind the
robot, blightscout/app.py: a stop may come while they are drawn). What was not drawn is listed in `skipped` (file
names under plots/), for run.json and the report ("drawn when the run is resumed")."""
from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any


def stop_deadline(stop: threading.Event | None, budget_s: float) -> float:
    """The time.monotonic() deadline `budget_s` after a stop signal: its StopRequest.signalled_at when it has one,
    else now (the moment the stop is seen)."""
    t0 = getattr(stop, "signalled_at", None)
    return (time.monotonic() if t0 is None else t0) + float(budget_s)


class PlotBudget:
    """Draws plots (`draw`) while the deadline and the skip event allow; records the ones it left out."""

    def __init__(self, deadline: float | None = None, skip: threading.Event | None = None,
                 stop: threading.Event | None = None, stop_budget_s: float = 0.0):
        self.deadline = deadline
        self.skip = skip if skip is not None or stop is None else getattr(stop, "again", None)   # its second signal
        self.stop, self.stop_budget_s = stop, stop_budget_s
        self.skipped: list[str] = []
        self._slowest_s = 0.0
        self._later: list[tuple[str, Callable[[], Any]]] = []

    def allows(self) -> bool:
        """Whether one more plot may be started now (its cost guessed as the slowest plot so far, in s)."""
        if self.skip is not None and self.skip.is_set():
            return False
        if self.deadline is None and self.stop is not None and self.stop.is_set():
            self.deadline = stop_deadline(self.stop, self.stop_budget_s)
        return self.deadline is None or time.monotonic() + self._slowest_s <= self.deadline

    def draw(self, name: str, fn: Callable[[], Any]) -> bool:
        """Run `fn` (which writes the plot `name`, e.g. "metrics.png") when allowed; True when it ran."""
        if not self.allows():
            self.skipped.append(name)
            return False
        t0 = time.monotonic()
        fn()
        self._slowest_s = max(self._slowest_s, time.monotonic() - t0)
        return True

    def later(self, name: str, fn: Callable[[], Any]) -> None:
        """Queue a plot of lower value (drawn by `draw_later`, after the ones drawn with `draw`)."""
        self._later.append((name, fn))

    def draw_later(self) -> None:
        """Draw (or skip) the queued plots, in the order they were queued."""
        queued, self._later = self._later, []
        for name, fn in queued:
            self.draw(name, fn)
