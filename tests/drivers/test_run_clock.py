"""The staleness clocks of drivers/run_clock.py, and the Husky driver's deadlines and the xArm stream watchdog's
window on them, with an injected time source (no threads, no sessions, no sleeps): a driver descheduled for 3 s
on a busy machine does not trip its odometry or e-stop deadline (or the watchdog) on the SIMULATED devices' run
clock, a real silence (a stuck stream) still does after its limit, and the real drivers' wall clock trips on the
same 3 s gap as before."""
from __future__ import annotations

from types import SimpleNamespace

import pytest

from drivers.base import BaseConfig, BaseFault
from drivers.husky_base import HuskyBase
from drivers.interlock import Interlock
from drivers.run_clock import WALL_CLOCK, ProgressWatch, RunClock


class Source:
    """An injected monotonic time source (s)."""

    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


class WallOn:
    """The real driver's wall clock, on an injected source (what WALL_CLOCK does with time.monotonic)."""

    simulated = False

    def __init__(self, source: Source):
        self.source = source

    def now(self) -> float:
        return self.source()

    def start(self) -> None:
        pass

    def close(self) -> None:
        pass


def _odom(x: float = 0.0):
    return SimpleNamespace(
        header=SimpleNamespace(stamp=SimpleNamespace(sec=1, nanosec=0)),
        pose=SimpleNamespace(pose=SimpleNamespace(position=SimpleNamespace(x=x, y=0.0),
                                                  orientation=SimpleNamespace(x=0.0, y=0.0, z=0.0, w=1.0))),
        twist=SimpleNamespace(twist=SimpleNamespace(linear=SimpleNamespace(x=0.0), angular=SimpleNamespace(z=0.0))))


def _released():
    return SimpleNamespace(data=False)


def _run(src: Source, base: HuskyBase, seconds: float, step: float = 0.02, messages: bool = True) -> list:
    """`seconds` of a running process: every `step` the time advances, odometry and e-stop state arrive (or
    not), and the interlock's check reads the driver's live fault. Returns the faults seen."""
    seen = []
    for _ in range(int(round(seconds / step))):
        src.t += step
        if messages:
            base._on_odom(_odom())
            base._on_estop(_released())
        seen.append(base.live_fault())
    return seen


def _base(clock) -> HuskyBase:
    return HuskyBase(BaseConfig(kind="fake", odom_timeout_s=0.5, estop_timeout_s=1.0), clock=clock)


def test_run_clock_counts_a_long_gap_as_max_gap_and_steady_time_in_full():
    src = Source()
    clock = RunClock(max_gap_s=0.1, tick_s=0.02, source=src)
    t0 = clock.now()
    for _ in range(50):          # 1 s of a process that runs: readings every 20 ms
        src.t += 0.02
        clock.now()
    assert clock.now() - t0 == pytest.approx(1.0)
    src.t += 3.0                 # descheduled for 3 s
    assert clock.now() - t0 == pytest.approx(1.1)
    assert (clock.gaps, clock.lost_s, clock.longest_gap_s) == (1, pytest.approx(2.9), pytest.approx(3.0))
    assert "descheduled 1 times" in clock.summary()
    with pytest.raises(ValueError, match="tick_s"):
        RunClock(max_gap_s=0.1, tick_s=0.1)


def test_a_descheduled_simulated_driver_waits_and_a_real_silence_trips():
    src = Source()
    base = _base(RunClock(max_gap_s=0.1, tick_s=0.02, source=src))
    assert not any(_run(src, base, 1.0))
    # the whole process is descheduled for 3 s: the odometry of those 3 s sits in the transport's queue
    src.t += 3.0
    assert base.live_fault() is None            # the first check after the gap: 0.1 s of run time, not 3 s
    assert base.state().odom_age_s == pytest.approx(0.1)
    assert not any(_run(src, base, 0.5))        # the queued messages arrive: fresh again, nothing tripped
    # a real silence while the process runs: stale after odom_timeout_s (0.5 s) of run time, as on the wall
    seen = _run(src, base, 0.7, messages=False)
    first = next(i for i, f in enumerate(seen) if f is not None)
    assert seen[first][0] is BaseFault.ODOM_STALE
    assert (first + 1) * 0.02 == pytest.approx(0.52)
    assert seen[-1][0] is BaseFault.ODOM_STALE
    # what the interlock's monitor reads (rule 3: stale odometry stops both)
    lock = Interlock(arm=SimpleNamespace(), base=base, cfg=base.cfg)
    assert lock.base_fault().startswith("base ODOM_STALE")


def test_estop_state_deadline_also_counts_run_time():
    src = Source()
    base = _base(RunClock(max_gap_s=0.1, tick_s=0.02, source=src))
    _run(src, base, 0.2)
    src.t += 5.0                                # longer than estop_timeout_s (1 s) and odom_timeout_s
    assert base.live_fault() is None
    for _ in range(60):                         # odometry flows, the e-stop state does not: a real silence
        src.t += 0.02
        base._on_odom(_odom())
    assert base.live_fault()[0] is BaseFault.ESTOP_STALE


def test_the_real_drivers_wall_clock_trips_on_the_same_gap():
    src = Source()
    base = _base(WallOn(src))
    assert not any(_run(src, base, 1.0))
    src.t += 3.0
    fault = base.live_fault()
    assert fault is not None and fault[0] is BaseFault.ODOM_STALE and "3.00 s" in fault[1]
    assert HuskyBase(BaseConfig(kind="husky")).clock is WALL_CLOCK   # the default: wall time


def test_the_watchdogs_window_counts_run_time_for_a_simulated_controller_only():
    src = Source()
    watch = ProgressWatch(RunClock(max_gap_s=0.1, tick_s=0.02, source=src))
    marker = 0.0
    for _ in range(50):                  # a stream making progress every 10 ms, the watchdog reading each period
        src.t += 0.01
        marker = src.t
        assert watch.stalled(marker) == 0.0
    src.t += 3.0                         # both threads descheduled for 3 s: not a stall of the stream
    assert watch.stalled(marker) == pytest.approx(0.1)
    src.t += 0.01
    assert watch.stalled(src.t) == 0.0   # the stream sends again
    stuck = src.t
    for _ in range(120):                 # a stream that stopped while the process runs: 1.2 s of run time
        src.t += 0.01
        stalled = watch.stalled(stuck)
    assert stalled == pytest.approx(1.2)
    from drivers.xarm_arm import XArmConfig, XArmDriver

    assert XArmDriver(XArmConfig()).clock is WALL_CLOCK   # a real box: the wall-time watchdog, unchanged
