"""How a parallel run (pytest-xdist, the README's `-n auto --dist loadfile`) spreads the test files over its
workers: how many workers `-n auto` starts, and in which order the files are handed out.

Workers. Much of the suite waits rather than computes: on fake controllers' timeouts, on a subprocess's
start-up, on a bus peer. With one worker per core those waits leave a core idle, so `-n auto` starts one
worker more than there are cores (PYTEST_XDIST_AUTO_NUM_WORKERS, pytest-xdist's own variable, still decides
when set).

Order. With --dist loadfile every file goes whole to one worker and the run ends when the last file does.
pytest-xdist hands the files out by their number of tests, most first, which leaves the files of one or two
long tests (two whole inspections, a kernel compile) to the end, where one worker runs them while the other
has nothing left. Here the files are handed out longest first (the classic "longest processing time"
schedule), by the seconds in DURATIONS_FILE (wall seconds per file, measured on the 2-core CI class of machine;
a file not listed counts as UNLISTED_S), keeping the order of the tests inside each file. The list only
orders the run: a stale entry costs balance, never a test. Regenerate it from a full run:

    python -m pytest -q -n auto --dist loadfile --durations=0 tests > durations.txt
    python -m tests.schedule durations.txt
"""
from __future__ import annotations

import os
import re
import sys
from collections import defaultdict
from pathlib import Path

DURATIONS_FILE = Path(__file__).with_name("file_seconds.txt")
UNLISTED_S = 5.0


def auto_workers() -> int:
    """Workers for `-n auto`: PYTEST_XDIST_AUTO_NUM_WORKERS when set, else the usable cores plus one."""
    env = os.environ.get("PYTEST_XDIST_AUTO_NUM_WORKERS")
    if env:
        return int(env)
    try:
        cores = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        cores = os.cpu_count() or 1
    return cores + 1


def file_seconds(path: Path = DURATIONS_FILE) -> dict[str, float]:
    """{test file (relative to the project, e.g. "tests/integration/test_row.py"): seconds} from `path`
    ("seconds file" per line, # comments); {} when the file is missing."""
    out: dict[str, float] = {}
    if not path.exists():
        return out
    for line in path.read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            seconds, name = line.split(None, 1)
            out[name] = float(seconds)
    return out


def longest_first(items: list, seconds: dict[str, float] | None = None) -> None:
    """Reorder pytest `items` in place: whole files, longest first (ties by path), each file's tests in their
    collected order."""
    seconds = file_seconds() if seconds is None else seconds
    by_file: dict[str, list] = {}
    for it in items:
        by_file.setdefault(it.nodeid.split("::", 1)[0], []).append(it)
    order = sorted(by_file, key=lambda f: (-seconds.get(f, UNLISTED_S), f))
    items[:] = [it for f in order for it in by_file[f]]


_DURATION = re.compile(r"^\s*(\d+(?:\.\d+)?)s\s+(?:setup|call|teardown)\s+(\S+?)::")


def seconds_from_durations(text: str) -> dict[str, float]:
    """Per-file seconds (setup + call + teardown of every test) from pytest's `--durations=0` report."""
    out: dict[str, float] = defaultdict(float)
    for line in text.splitlines():
        m = _DURATION.match(line)
        if m:
            out[m.group(2)] += float(m.group(1))
    return dict(out)


def main(argv: list[str]) -> int:
    if len(argv) != 1:
        print("usage: python -m tests.schedule DURATIONS_REPORT (pytest --durations=0 output)", file=sys.stderr)
        return 2
    seconds = seconds_from_durations(Path(argv[0]).read_text())
    if not seconds:
        print(f"{argv[0]}: no `--durations=0` lines (\"1.23s call tests/x.py::test\")", file=sys.stderr)
        return 1
    lines = [f"{s:.1f} {f}" for f, s in sorted(seconds.items(), key=lambda kv: (-kv[1], kv[0]))]
    DURATIONS_FILE.write_text("# seconds per test file (setup + call + teardown), longest first: the order a\n"
                              "# parallel run hands the files to its workers (tests/schedule.py)\n"
                              + "\n".join(lines) + "\n")
    print(f"{DURATIONS_FILE}: {len(lines)} files, {sum(seconds.values()):.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
