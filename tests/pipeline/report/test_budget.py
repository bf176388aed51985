"""pipeline.report.budget.PlotBudget: which plots an interrupted run's outputs draw within their time."""
from __future__ import annotations

import threading
import time

from pipeline.report.budget import PlotBudget


def test_without_a_deadline_every_plot_is_drawn_in_order_the_queued_ones_last():
    drawn: list[str] = []
    b = PlotBudget()
    b.later("pr.png", lambda: drawn.append("pr"))
    assert b.draw("a.png", lambda: drawn.append("a")) and b.draw("b.png", lambda: drawn.append("b"))
    b.draw_later()
    assert drawn == ["a", "b", "pr"] and b.skipped == []


def test_a_passed_deadline_skips_every_plot_and_lists_it():
    drawn: list[str] = []
    b = PlotBudget(deadline=time.monotonic() - 0.01)
    b.later("pr.png", lambda: drawn.append("pr"))
    assert not b.draw("a.png", lambda: drawn.append("a"))
    b.draw_later()
    assert drawn == [] and b.skipped == ["a.png", "pr.png"]


def test_a_plot_that_would_not_fit_like_the_slowest_so_far_is_not_started():
    b = PlotBudget(deadline=time.monotonic() + 0.3)
    assert b.draw("slow.png", lambda: time.sleep(0.2))      # started in time; took 0.2 s
    assert not b.draw("next.png", lambda: None)              # 0.2 s more would pass the deadline
    assert b.skipped == ["next.png"]


def test_the_skip_event_a_second_signal_stops_the_rest_at_once():
    skip = threading.Event()
    b = PlotBudget(deadline=time.monotonic() + 3600, skip=skip)
    assert b.draw("a.png", skip.set)
    assert not b.draw("b.png", lambda: None) and b.skipped == ["b.png"]


# outputs written behind the robot (blightscout/app.py run_inspection outputs_behind: a row's tree while the robot
# goes on): every plot, unless a stop comes while they are drawn; then as after a stop in the loop

def test_with_a_stop_event_not_set_every_plot_is_drawn():
    b = PlotBudget(stop=threading.Event(), stop_budget_s=5.0)
    assert all(b.draw(f"{k}.png", lambda: time.sleep(0.01)) for k in range(3)) and b.skipped == []


def test_a_stop_while_they_are_drawn_leaves_the_plots_past_its_budget_after_the_signal():
    stop = threading.Event()
    b = PlotBudget(stop=stop, stop_budget_s=5.0)
    assert b.draw("a.png", lambda: None)
    stop.set()
    stop.signalled_at = time.monotonic() - 6.0          # a StopRequest's first signal, 6 s ago
    assert not b.draw("b.png", lambda: None) and b.skipped == ["b.png"]
    plain = threading.Event()                           # a plain event: the budget runs from when it is seen
    b = PlotBudget(stop=plain, stop_budget_s=5.0)
    plain.set()
    assert b.draw("a.png", lambda: None) and b.deadline is not None


def test_a_second_signal_of_the_stop_skips_the_rest_at_once():
    stop = threading.Event()
    stop.again = threading.Event()
    b = PlotBudget(stop=stop, stop_budget_s=5.0)
    assert b.draw("a.png", stop.again.set)
    assert not b.draw("b.png", lambda: None) and b.skipped == ["b.png"]
