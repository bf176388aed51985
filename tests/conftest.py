"""Shared test fixtures: loopback bus configs on free ports, and the guard against leaked Zenoh sessions.

A Zenoh session left open with a Python callback hangs the interpreter at exit (pytest prints "passed" and
never returns), so every test is checked: a session it opened and did not close is closed here and the test
fails, naming itself.

Parallel runs (``-n 2``, pytest-xdist): each worker enters a network namespace of its own (tests/netns.py), and
work that costs minutes is done once for the whole run, not once per worker (tests/run_once.py: the numba
kernels' warm-up, the integration tests' shared inspection and reachability map).
"""
from __future__ import annotations

import os
import random
import socket
import time
from pathlib import Path

import pytest

pytest_plugins = ["pytester"]

os.environ.setdefault("NUMBA_CACHE_DIR", os.path.join(os.path.dirname(__file__), "..", ".numba_cache"))


def free_port() -> int:
    """A port free a moment ago (another process may take it before it is used: prefer port 0 or
    unique_loopback_hub() for bus hubs)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def unique_loopback_hub(port: int = 7447) -> str:
    """A hub endpoint on an address of 127.0.0.0/8 that no other test picks (random per call): parallel tests
    and runs never race for a port that only looked free."""
    rng = random.Random(os.getpid() * 1_000_003 + time.monotonic_ns())
    return f"tcp/127.{rng.randint(1, 254)}.{rng.randint(1, 254)}.{rng.randint(2, 254)}:{port}"


@pytest.fixture
def bus_config():
    """A BusConfig whose hub is on a loopback address of its own (robot name "test")."""
    from bus.session import BusConfig

    return BusConfig(robot="test", hub=unique_loopback_hub())


_WARMED: list[bool] = []


def _warm_kernels_once() -> None:
    """Compile (or load) the run's numba kernels in this process, into the on-disk cache under
    $NUMBA_CACHE_DIR (robot_model/kernel_cache.py), as `blightscout workspace prepare` does
    (blightscout.app.kernel_groups, pipeline.warmup.warm_groups); once per session. The reachability map it
    needs (3000 samples) goes to a temp dir of its own, removed afterwards."""
    if _WARMED:
        return
    import shutil
    import tempfile

    from blightscout.app import build_robot, build_scene, kernel_groups
    from blightscout.config import load_config
    from pipeline.warmup import warm_groups
    from tests.run_once import file_lock, try_file_lock

    old = os.environ.get("BLIGHTSCOUT_CACHE_DIR")
    tmp = tempfile.mkdtemp(prefix="warm_kernels_cache")
    os.environ["BLIGHTSCOUT_CACHE_DIR"] = tmp
    try:
        cfg = load_config(None, {"workspace": {"n_samples": 3000}})
        groups = kernel_groups(cfg, build_robot(cfg, cfg.run.speed_scale), build_scene(cfg))
        # one lock per kernel group beside the cache: parallel workers (or two sessions on one cache) split
        # the groups, each compiling those it gets first, then each loads the others' from the cache once
        # their compiler lets go of the lock (numba's cache writes are atomic renames; two processes
        # compiling the same kernels would only cost minutes of CPU)
        locks = Path(os.environ["NUMBA_CACHE_DIR"])
        by_others = []
        for g in groups:
            with try_file_lock(locks / f"warm_kernels.{g.name}.lock") as mine:
                if mine:
                    warm_groups([g], lambda _: None)
                else:
                    by_others.append(g)
        for g in by_others:
            with file_lock(locks / f"warm_kernels.{g.name}.lock"):
                warm_groups([g], lambda _: None)
        _WARMED.append(True)
    finally:
        if old is None:
            os.environ.pop("BLIGHTSCOUT_CACHE_DIR", None)
        else:
            os.environ["BLIGHTSCOUT_CACHE_DIR"] = old
        shutil.rmtree(tmp, ignore_errors=True)


def _xdist_worker() -> bool:
    return bool(os.environ.get("PYTEST_XDIST_WORKER"))


_WARM_BEFORE_FIRST_TEST: list[bool] = []


def pytest_collection_finish(session):
    """When a collected test requests `warm_kernels`, warm them now, before the first test: the one-time
    compile (minutes on a busy 2-core machine) then counts against no test's timeout, and no test that
    runs kernels in-process compiles them. A parallel worker warms before its first test instead
    (pytest_runtest_protocol): the controller hands out no test before every worker has collected, so a
    compile here would hold up the other worker (and it cannot take a share of the kernel groups)."""
    if session.config.option.collectonly or not any(
            "warm_kernels" in getattr(item, "fixturenames", ()) for item in session.items):
        return
    if _xdist_worker():
        _WARM_BEFORE_FIRST_TEST.append(True)
        return
    reporter = session.config.pluginmanager.get_plugin("terminalreporter")
    if reporter is not None:
        reporter.write_line("warm_kernels: compiling or loading the run's numba kernels once (tests/conftest.py)")
    _warm_kernels_once()


@pytest.hookimpl(hookwrapper=True, tryfirst=True)
def pytest_runtest_protocol(item):
    """A parallel worker's warm-up (pytest_collection_finish), before its first test, outside pytest-timeout's
    timer (this wrapper is outside its: tryfirst), so neither the compile nor the wait for another worker's
    share counts against that test's timeout."""
    if not _WARMED and (_WARM_BEFORE_FIRST_TEST or "warm_kernels" in getattr(item, "fixturenames", ())):
        try:
            _warm_kernels_once()
        except Exception:  # noqa: BLE001 - the fixture tries again and the test reports the error
            pass
    yield


@pytest.fixture(scope="session")
def warm_kernels():
    """The run's numba kernels in the on-disk cache: a test that starts `blightscout inspect` / `row` / `drivers`
    as a subprocess then finds them cached instead of paying the one-time compile inside its subprocess
    timeout. Warmed before the first test (pytest_collection_finish); requested only by those tests, so a
    unit test, or a run of tests none of which asks for it, stays fast."""
    _warm_kernels_once()


@pytest.fixture(autouse=True)
def _no_leaked_zenoh_sessions(request):
    try:
        from bus import session as bus_session
    except Exception:  # noqa: BLE001 - bus not importable: nothing to guard
        yield
        return
    before = {id(s) for s in bus_session.open_sessions()}
    yield
    leaked = [s for s in bus_session.open_sessions() if id(s) not in before]
    for s in leaked:
        s.close()
    if leaked:
        pytest.fail(f"{request.node.nodeid} leaked {len(leaked)} Zenoh session(s); close them (node.close())")


def pytest_configure(config):
    # Port 502 for the fake xArm controller without root: re-run inside a user + network namespace.
    from tests import netns

    netns.maybe_reexec(config)
    if getattr(config.option, "dist", "no") == "loadfile":
        # hand the files out in the order pytest_collection_modifyitems gives (tests/schedule.py), not by
        # their number of tests
        config.option.loadscopereorder = False
    if _xdist_worker():  # a parallel worker: a loopback of its own (tests/netns.py)
        why_not = netns.enter_worker_namespace()
        workeroutput = getattr(config, "workeroutput", None)
        if workeroutput is not None:
            workeroutput["netns_why_not"] = why_not


def pytest_collection_modifyitems(session, config, items):
    """A parallel worker's files, longest first (tests/schedule.py): the run does not end on one worker
    running the last long file alone. Every worker sorts alike, so their collections stay identical."""
    if _xdist_worker():          # (a worker's own config says dist "no": it runs what it is sent)
        from tests.schedule import longest_first

        longest_first(items)


@pytest.hookimpl(optionalhook=True)
def pytest_xdist_auto_num_workers(config):
    """`-n auto`: one worker more than the cores (tests/schedule.py: much of the suite waits)."""
    from tests.schedule import auto_workers

    return auto_workers()


_WORKER_NETNS: dict[str, str | None] = {}


@pytest.hookimpl(optionalhook=True)
def pytest_testnodedown(node, error):
    """(controller of a parallel run) what each worker said about its network namespace."""
    out = getattr(node, "workeroutput", None) or {}
    if "netns_why_not" in out:
        _WORKER_NETNS[node.gateway.id] = out["netns_why_not"]


def pytest_terminal_summary(terminalreporter):
    from tests import netns

    line = netns.summary_line()
    if line:
        terminalreporter.write_line(line, yellow="SKIPPED" in line)
    line = netns.worker_summary_line(_WORKER_NETNS)
    if line:
        terminalreporter.write_line(line, yellow="shared" in line)


def pytest_sessionfinish(session, exitstatus):
    _EXIT["status"] = int(exitstatus)
    try:
        from bus.session import close_all_sessions
    except Exception:  # noqa: BLE001
        return
    close_all_sessions()


_EXIT = {"status": 0}


def pytest_unconfigure(config):
    """A thread that is not a daemon and still runs now would keep the interpreter from exiting after the
    summary ("passed", then nothing): they get 10 s together to end, then the rest are named on stderr and
    the process exits with the session's own status instead of hanging."""
    import sys
    import threading

    deadline = time.monotonic() + 10.0
    left = [t for t in threading.enumerate() if t is not threading.main_thread() and not t.daemon]
    for t in left:
        t.join(max(0.0, deadline - time.monotonic()))
    left = [t for t in left if t.is_alive()]
    if left:
        names = ", ".join(sorted(t.name for t in left))
        print(f"pytest: {len(left)} non-daemon thread(s) still running after the session, which would keep the "
              f"interpreter from exiting: {names} (a test started them and did not stop them); exiting "
              f"with the session's status {_EXIT['status']}", file=sys.stderr, flush=True)
        sys.stdout.flush()
        os._exit(_EXIT["status"])
