"""The clocks a driver measures a silence on: wall time (the real device), or the time this process could run.

A staleness deadline ("no odometry for 0.5 s") asks how long a stream has been silent. On the robot that is
wall time (`WALL_CLOCK`, `time.monotonic`): the driver's host is the robot's own computer and its deadlines are
what the hardware needs.

A SIMULATED device shares a busy machine with its driver: when the driver's process is descheduled (or its
receive thread waits for the GIL behind the renderer or the map) for 3 s, the messages that arrived meanwhile
sit in the transport's queue, and the first check after the gap sees a 3 s silence that never happened on the
wire. `RunClock` counts only time the watching process was able to run: monotonic seconds, except that every
gap between two of its readings longer than `max_gap_s` counts as `max_gap_s`. A ticker thread reads it every
`tick_s` while it is started, so a process that runs sees `RunClock` advance as fast as wall time (a real
silence is timed exactly, to within `max_gap_s`), and a process that did not run for 3 s sees it advance by
`max_gap_s`. Used for the SIMULATED Husky (blightscout/mobile_base.py) and the xArm driver's stream watchdog
against the fake controller (blightscout/app.py, `ProgressWatch`) only; docs/base.md, "Deadlines under load".

Units: seconds. Both clocks are monotonic and thread-safe; `now()` values are comparable only within one clock.
"""
from __future__ import annotations

import threading
import time
from collections.abc import Callable


class WallClock:
    """`time.monotonic`: the deadlines of a real device."""

    simulated = False

    def now(self) -> float:
        return time.monotonic()

    def start(self) -> None:
        pass

    def close(self) -> None:
        pass


WALL_CLOCK = WallClock()


class RunClock:
    """Seconds this process was able to run (module docstring): monotonic time from `source`, with each gap
    between two readings over `max_gap_s` counted as `max_gap_s`. `start()` runs the ticker thread (a reading
    every `tick_s`), `close()` stops it; start/close nest (a count), so several users may share one clock."""

    simulated = True

    def __init__(self, max_gap_s: float = 0.1, tick_s: float = 0.02,
                 source: Callable[[], float] = time.monotonic):
        if not 0 < tick_s < max_gap_s:
            raise ValueError(f"RunClock: need 0 < tick_s < max_gap_s, got tick_s={tick_s}, max_gap_s={max_gap_s}")
        self.max_gap_s, self.tick_s, self._source = float(max_gap_s), float(tick_s), source
        self._lock = threading.Lock()
        self._last = source()
        self._run = 0.0
        self.gaps = 0                  # readings that found a gap over max_gap_s (the process was descheduled)
        self.lost_s = 0.0              # wall seconds those gaps did not count
        self.longest_gap_s = 0.0       # the longest gap between two readings (wall seconds)
        self._users = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def now(self) -> float:
        """The run time (s) now; every call is a reading."""
        with self._lock:
            t = self._source()
            gap = max(t - self._last, 0.0)
            self._last = t
            self.longest_gap_s = max(self.longest_gap_s, gap)
            if gap > self.max_gap_s:
                self.gaps += 1
                self.lost_s += gap - self.max_gap_s
                gap = self.max_gap_s
            self._run += gap
            return self._run

    def summary(self) -> str:
        """One line: how often the process was descheduled past max_gap_s and for how long."""
        return (f"descheduled {self.gaps} times for more than {self.max_gap_s:g} s (longest {self.longest_gap_s:.2f} s; "
                f"{self.lost_s:.1f} s not counted)")

    def start(self) -> None:
        with self._lock:
            self._users += 1
            if self._thread is not None:
                return
            self._stop.clear()
            self._thread = threading.Thread(target=self._tick, name="run-clock", daemon=True)
        self.now()            # a gap before start (an idle clock) is not counted as run time
        self._thread.start()

    def close(self) -> None:
        with self._lock:
            self._users = max(self._users - 1, 0)
            if self._users or self._thread is None:
                return
            thread, self._thread = self._thread, None
        self._stop.set()
        thread.join(timeout=2.0)

    def _tick(self) -> None:
        while not self._stop.wait(self.tick_s):
            self.now()


class ProgressWatch:
    """How long a progress marker (any value that changes with each step of progress, e.g. the monotonic time of
    a stream's last send) has stood still, in seconds of `clock`: the time from the first reading that saw its
    current value. With a `RunClock`, a watcher descheduled together with the thread it watches does not count
    the gap as a stall."""

    def __init__(self, clock: WallClock | RunClock):
        self.clock = clock
        self._seen: object = None
        self._at = clock.now()

    def stalled(self, marker: object) -> float:
        now = self.clock.now()
        if marker != self._seen:
            self._seen, self._at = marker, now
        return now - self._at
