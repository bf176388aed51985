"""tests/schedule.py: the parallel run's worker count and file order."""
from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

from tests import schedule

ROOT = Path(__file__).resolve().parents[1]


def _items(*nodeids: str) -> list:
    return [SimpleNamespace(nodeid=n) for n in nodeids]


def test_files_go_longest_first_and_keep_their_tests_order():
    items = _items("tests/a.py::t1", "tests/b.py::t1", "tests/a.py::t2", "tests/c.py::t1", "tests/b.py::t2",
                   "tests/d.py::t1")
    schedule.longest_first(items, {"tests/b.py": 30.0, "tests/a.py": 2.0, "tests/c.py": 2.0})
    # b (30 s), then the unlisted d (UNLISTED_S = 5 s), then a and c (2 s each, by path)
    assert [i.nodeid for i in items] == ["tests/b.py::t1", "tests/b.py::t2", "tests/d.py::t1", "tests/a.py::t1",
                                         "tests/a.py::t2", "tests/c.py::t1"]


def test_seconds_per_file_from_a_durations_report(tmp_path, monkeypatch):
    report = ("============================ slowest durations =============================\n"
              "12.50s call     tests/x/test_a.py::test_one[p]\n"
              "1.25s setup    tests/x/test_a.py::test_one[p]\n"
              "0.25s teardown tests/y.py::test_two\n"
              "(3 durations < 0.005s hidden.  Use -vv to show these durations.)\n")
    assert schedule.seconds_from_durations(report) == {"tests/x/test_a.py": 13.75, "tests/y.py": 0.25}
    (tmp_path / "d.txt").write_text(report)
    monkeypatch.setattr(schedule, "DURATIONS_FILE", tmp_path / "file_seconds.txt")
    assert schedule.main([str(tmp_path / "d.txt")]) == 0
    assert schedule.file_seconds(tmp_path / "file_seconds.txt") == {"tests/x/test_a.py": 13.8, "tests/y.py": 0.2}
    listed = schedule.file_seconds()        # the committed list: most of the suite's files, and real ones
    assert len(listed) > 100 and sum((ROOT / f).is_file() for f in listed) > 0.9 * len(listed)


def test_auto_workers_is_the_cores_plus_one_unless_xdist_is_told(monkeypatch):
    monkeypatch.delenv("PYTEST_XDIST_AUTO_NUM_WORKERS", raising=False)
    monkeypatch.setattr(schedule.os, "sched_getaffinity", lambda pid: {0, 1}, raising=False)
    assert schedule.auto_workers() == 3
    monkeypatch.setenv("PYTEST_XDIST_AUTO_NUM_WORKERS", "2")
    assert schedule.auto_workers() == 2
