"""The row's outputs worker (blightscout/row.py outputs_executor) runs [run] outputs_nice nice steps below the
process, on Linux its own thread alone: read from /proc/self/task/<tid>/stat (field 19, the nice value)."""
from __future__ import annotations

import sys
import threading
from pathlib import Path

import pytest

from blightscout.config import load_config
from blightscout.row import outputs_executor

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="a thread's own nice value is Linux's")


def _nice(tid: int) -> int:
    """Field 19 of /proc/self/task/<tid>/stat (after the command name in parentheses, which may hold spaces)."""
    text = Path(f"/proc/self/task/{tid}/stat").read_text()
    return int(text[text.rindex(")") + 2:].split()[16])


def _worker_and_child(nice: int) -> tuple[int, int, str]:
    """The worker's nice value, that of a thread it starts, and the worker's name."""
    def child_nice() -> int:
        out: list[int] = []
        t = threading.Thread(target=lambda: out.append(_nice(threading.get_native_id())))
        t.start()
        t.join(10)
        return out[0]

    with outputs_executor(nice) as pool:
        return pool.submit(lambda: (_nice(threading.get_native_id()), child_nice(),
                                    threading.current_thread().name)).result(timeout=30)


def test_the_outputs_worker_alone_is_lowered_by_the_configured_steps():
    main = _nice(threading.get_native_id())
    nice = load_config(None, {"run": {"outputs_nice": 10}}).run.outputs_nice
    assert nice == 10
    worker, child, name = _worker_and_child(nice)
    assert worker == min(19, main + nice) and name.startswith("tree-outputs")
    assert child == worker                       # a thread it starts inherits it (the outputs start none)
    assert _nice(threading.get_native_id()) == main          # the row's own thread is unchanged
    later: list[int] = []
    t = threading.Thread(target=lambda: later.append(_nice(threading.get_native_id())))
    t.start()
    t.join(10)
    assert later == [main]                       # nor do threads the row starts afterwards inherit it


def test_outputs_nice_0_the_default_keeps_the_process_priority():
    main = _nice(threading.get_native_id())
    assert load_config(None, {}).run.outputs_nice == 0
    assert _worker_and_child(0)[:2] == (main, main)
