"""Work done once per test run and shared by the run's parallel pytest-xdist workers.

With ``-n 2`` every worker is a pytest session of its own: a session-scope fixture runs once in EACH worker
that needs it. For the costly ones (a whole SIMULATED inspection, a reachability map) this module follows the
recipe of pytest-xdist's documentation: the first worker to ask does the work in a folder shared by all
workers of the run (the parent of the workers' base temp dirs), under a file lock, and leaves its result
there; a worker that asks later waits for the lock and reads that result. Without xdist the folder is the
session's own base temp dir and nothing changes.
"""
from __future__ import annotations

import fcntl
import os
import pickle
import shutil
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any


@contextmanager
def file_lock(path: Path) -> Iterator[None]:
    """An exclusive lock (flock(2)) on `path`, created if missing, held for the `with` body; other
    processes wait. The kernel drops it when the holder dies, so a killed worker never leaves it stuck."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


@contextmanager
def try_file_lock(path: Path) -> Iterator[bool]:
    """The lock of file_lock without waiting: yields True (held for the `with` body) or False (another
    process holds it)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            yield False
            return
        try:
            yield True
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def run_root(tmp_path_factory) -> Path:
    """The folder shared by every worker of this run: pytest-N/ when a worker's base temp dir is
    pytest-N/popen-gwK/ (xdist), else the session's base temp dir."""
    base = tmp_path_factory.getbasetemp()
    return base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base


def shared_dir(tmp_path_factory, name: str) -> Path:
    """A folder `name` under run_root, the same for every worker (created if missing). Whatever is written
    into it must be written whole under a temp name and renamed, as two workers may write it at once."""
    d = run_root(tmp_path_factory) / name
    d.mkdir(parents=True, exist_ok=True)
    return d


def once(tmp_path_factory, name: str, make: Callable[[Path], Any]) -> tuple[Any, Path]:
    """(make(folder), folder) for this run, made once: the first worker to get here calls `make` with an empty
    folder run_root/name/ and keeps its (picklable) result in run_root/name.pickle; the others wait for it
    and load that result. `make` writes only into its folder, and the callers only read it. If `make`
    raises, the error is this worker's, and the next worker to ask tries again from an empty folder."""
    root = run_root(tmp_path_factory)
    folder, result = root / name, root / f"{name}.pickle"
    with file_lock(root / f"{name}.lock"):
        if result.exists():
            return pickle.loads(result.read_bytes()), folder
        shutil.rmtree(folder, ignore_errors=True)   # left by a worker whose `make` failed
        folder.mkdir(parents=True)
        value = make(folder)
        tmp = root / f"{name}.pickle.tmp"
        tmp.write_bytes(pickle.dumps(value))
        os.replace(tmp, result)
        return value, folder
