"""Real-time scheduling for the arm stream where the system allows it, and one line saying what was granted.

Linux applies both sched_setscheduler(0, ...) and setpriority(PRIO_PROCESS, tid, ...) to the calling THREAD
only, and threads started afterwards inherit it: the stream process calls this first thing, so the SDK's
reply and report threads it then starts run at the same priority as the stream loop.

SCHED_FIFO needs CAP_SYS_NICE (root in most containers has it; a user needs an rtprio limit in
/etc/security/limits.conf). A SCHED_FIFO thread runs before every normal thread on its core until it sleeps,
and the kernel's RT throttling (sched_rt_runtime_us, 95 % by default) is the only backstop, so the stream
must sleep between samples (spin_s = 0 under real-time priority).
"""
from __future__ import annotations

import os
import threading

#: the nice value tried when SCHED_FIFO is not permitted (raising priority also needs CAP_SYS_NICE or a
#: nice limit; lowering is always allowed, so this can fail too)
FALLBACK_NICE = -10


def apply_realtime_priority(priority: int) -> str:
    """Give the calling thread SCHED_FIFO at `priority` (1-99), else nice FALLBACK_NICE; 0 does nothing.

    Returns "" for 0, else one line saying what the thread got (and why not more)."""
    if priority <= 0:
        return ""
    if not hasattr(os, "sched_setscheduler"):  # pragma: no cover - not Linux
        return "real-time priority not available on this OS: normal priority"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(priority)))
        return f"SCHED_FIFO priority {int(priority)}"
    except OSError as e:
        why = f"SCHED_FIFO {int(priority)} not permitted ({e.strerror}: needs CAP_SYS_NICE or an rtprio limit)"
    try:
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), FALLBACK_NICE)
        return f"{why}; running at nice {FALLBACK_NICE} instead"
    except OSError as e:
        return f"{why}; nice {FALLBACK_NICE} not permitted either ({e.strerror}): normal priority"
