"""blightscout.app._PlotsUntilStopped, the plots' budget of outputs written behind (a row's tree while the robot
goes on): every plot, unless a stop comes while they are drawn; then as after a stop in the loop."""
from __future__ import annotations

import threading
import time

from blightscout.app import _PlotsUntilStopped


def test_without_a_stop_every_plot_is_drawn():
    b = _PlotsUntilStopped(threading.Event(), 5.0)
    assert all(b.draw(f"{k}.png", lambda: time.sleep(0.01)) for k in range(3)) and b.skipped == []


def test_a_stop_while_they_are_drawn_leaves_the_plots_past_its_budget():
    stop = threading.Event()
    b = _PlotsUntilStopped(stop, 5.0)
    assert b.draw("a.png", lambda: None)
    stop.set()
    stop.signalled_at = time.monotonic() - 6.0          # a StopRequest's first signal, 6 s ago
    assert not b.draw("b.png", lambda: None) and b.skipped == ["b.png"]
    plain = threading.Event()                           # a plain event: the budget runs from when it is seen
    b = _PlotsUntilStopped(plain, 5.0)
    plain.set()
    assert b.draw("a.png", lambda: None) and b.deadline is not None


def test_a_second_signal_skips_the_rest_at_once():
    stop = threading.Event()
    stop.again = threading.Event()
    b = _PlotsUntilStopped(stop, 5.0)
    assert b.draw("a.png", stop.again.set)
    assert not b.draw("b.png", lambda: None) and b.skipped == ["b.png"]
