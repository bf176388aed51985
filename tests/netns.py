"""Port 502 without root: the test session re-runs itself inside a user and network namespace.

The fake xArm controller must listen on the SDK's fixed ports (502, 30001-30003; the SDK has no port argument,
DRIVERS.md §1.6 item 8), and binding 502 needs root or CAP_NET_BIND_SERVICE. A non-root user can get that
capability over a network namespace of their own: ``unshare --user --map-root-user --net`` makes them root
inside a new user namespace that owns a new network namespace, where privileged ports are allowed, and whose
loopback (brought up here) carries 127.0.0.0/8 like the host's. Nothing outside changes: files are accessed
with the user's own rights, and the namespace has no other interface (the tests need none).

:func:`maybe_reexec` (called from tests/conftest.py) replaces a non-root pytest process that cannot bind 502 by
the same command line inside such a namespace, when ``unshare`` works; otherwise the session goes on and the
tests that need port 502 skip, with :func:`summary_line` saying why in the pytest summary.

Parallel sessions (pytest-xdist, ``-n 2``): each worker process enters a network namespace of its own
(:func:`enter_worker_namespace`, from tests/conftest.py's ``pytest_configure``), inside the user namespace above
or, as root, directly. Two workers then never share a loopback: both may run a fake controller on
127.0.0.N:502 / 30001-30003 at once, an SDK client left over in one worker never reaches the other's fake, and a
port found free by one worker (``free_port()``) cannot be taken by the other before it is used. Where a worker
cannot (no CAP_SYS_ADMIN over its user namespace, e.g. an unprivileged container), it says why
(:func:`worker_summary_line`) and shares the host's loopback.
"""
from __future__ import annotations

import ctypes
import errno
import fcntl
import os
import shutil
import socket
import struct
import subprocess
import sys
import tempfile

#: Set in the re-run session (so it does not re-run again): "1" inside the namespace.
ENV_INSIDE = "BLIGHTSCOUT_TEST_NETNS"
#: Set to "0" to never enter a namespace (the port-502 tests then skip for a non-root user).
ENV_ALLOW = "BLIGHTSCOUT_TEST_ALLOW_NETNS"
#: Why the parent session could not enter a namespace (passed down so the summary can say it).
ENV_WHY_NOT = "BLIGHTSCOUT_TEST_NETNS_WHY_NOT"

UNSHARE = ("unshare", "--user", "--map-root-user", "--net")

#: unshare(2)'s flag for a new network namespace (linux/sched.h); Python 3.11 has no os.unshare.
CLONE_NEWNET = 0x40000000


def can_bind_port_502() -> bool:
    """Whether this process may bind a privileged port on loopback (root, CAP_NET_BIND_SERVICE, a low
    ip_unprivileged_port_start, or inside our namespace). A port in use counts as allowed."""
    with socket.socket() as s:
        try:
            s.bind(("127.0.0.1", 502))
        except OSError as e:
            return e.errno not in (errno.EACCES, errno.EPERM)
    return True


def loopback_up() -> None:
    """Bring ``lo`` up in this network namespace (a fresh one has it down): SIOCGIFFLAGS / SIOCSIFFLAGS."""
    siocgifflags, siocsifflags, iff_up = 0x8913, 0x8914, 0x1
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        got = fcntl.ioctl(s, siocgifflags, struct.pack("16sH22x", b"lo", 0))
        flags = struct.unpack("16sH22x", got)[1]
        if not flags & iff_up:
            fcntl.ioctl(s, siocsifflags, struct.pack("16sH22x", b"lo", flags | iff_up))


def _unshare_problem() -> str | None:
    """None when ``unshare --user --map-root-user --net`` runs here, else why not (one line)."""
    if shutil.which("unshare") is None:
        return "the unshare command (util-linux) is not installed"
    try:
        r = subprocess.run([*UNSHARE, "--", sys.executable, "-c", "pass"], capture_output=True, text=True,
                           timeout=20)
    except (OSError, subprocess.TimeoutExpired) as e:
        return f"unshare failed: {e}"
    if r.returncode != 0:
        lines = (r.stderr or "").strip().splitlines()
        return f"unshare failed: {lines[-1] if lines else f'exit status {r.returncode}'}"
    return None


def maybe_reexec(config) -> None:
    """Inside the namespace: bring loopback up. Outside, as a non-root user who cannot bind 502: replace this
    pytest process by the same command in a user + network namespace (if unshare works here)."""
    if os.environ.get(ENV_INSIDE) == "1":
        loopback_up()
        return
    if os.environ.get(ENV_ALLOW) == "0" or os.geteuid() == 0 or can_bind_port_502():
        return
    problem = _unshare_problem()
    if problem is not None:
        os.environ[ENV_WHY_NOT] = problem
        return
    capman = config.pluginmanager.getplugin("capturemanager")
    if capman is not None:  # pytest redirects fds 1/2 by now; the new process must write to the real ones
        capman.stop_global_capturing()
    sys.stdout.write("tests: not root, so the session runs in a user + network namespace (unshare) where the "
                     "fake xArm controller can bind port 502\n")
    sys.stdout.flush()
    sys.stderr.flush()
    os.chdir(config.invocation_params.dir)
    # Inside, this user is uid 0 and pytest's /tmp/pytest-of-<user> (owned by the real uid, which the namespace
    # shows as another) would be refused: give the inner session a temp root of its own.
    temproot = os.path.join(tempfile.gettempdir(), f"blightscout-tests-netns-uid{os.getuid()}")
    os.makedirs(temproot, mode=0o700, exist_ok=True)
    env = dict(os.environ, **{ENV_INSIDE: "1", "PYTEST_DEBUG_TEMPROOT": temproot})
    argv = [*UNSHARE, "--", sys.executable, "-m", "pytest", *config.invocation_params.args]
    os.execvpe(argv[0], argv, env)


def enter_worker_namespace() -> str | None:
    """Move this (pytest-xdist worker) process into a new network namespace with its loopback up; None when
    done, else why not (one line). Called from the main thread before any test: unshare(2) moves the calling
    thread, and every thread and subprocess a test starts later from it follows (xdist's own I/O thread,
    started earlier, stays outside: it only uses the pipes to the controller)."""
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.unshare(CLONE_NEWNET) != 0:
        return f"unshare(CLONE_NEWNET) failed: {os.strerror(ctypes.get_errno())}"
    try:
        loopback_up()
    except OSError as e:
        return f"bringing lo up in the worker's network namespace failed: {e}"
    return None


def worker_summary_line(why_not: dict[str, str | None]) -> str | None:
    """One line for the summary of a parallel session: {worker id: None if it ran in a network namespace of its
    own, else why not}."""
    if not why_not:
        return None
    shared = {w: why for w, why in sorted(why_not.items()) if why}
    if not shared:
        return f"xdist: each of the {len(why_not)} workers ran in a network namespace of its own (tests/netns.py)"
    first = next(iter(shared.values()))
    return (f"xdist: {', '.join(shared)} shared the host's loopback with the other workers ({first}): "
            f"fixed ports (the fake xArm controller's 502) may collide")


def summary_line() -> str | None:
    """One line for the pytest summary when the session is not plain root: where the port-502 tests ran."""
    if os.environ.get(ENV_INSIDE) == "1":
        return "port-502 tests (real xArm SDK vs the fake controller) ran in a user + network namespace (not root)"
    if os.geteuid() == 0 or can_bind_port_502():
        return None
    why = os.environ.get(ENV_WHY_NOT) or f"{ENV_ALLOW}=0"
    return f"port-502 tests (real xArm SDK vs the fake controller) SKIPPED: not root, and no namespace: {why}"
