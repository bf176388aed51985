"""A parallel run's workers (pytest-xdist, tests/conftest.py): each has a loopback of its own, so both can run
the fake xArm controller on 127.0.0.N's fixed ports at the same time (tests/netns.py); work made `once`
(tests/run_once.py) is made by one worker and read by the other; and the summary says where the workers ran."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# run by BOTH workers at once (--dist each): each holds the SDK's four fixed ports on one address until the
# other holds them too (a rendezvous through files, bounded), and both ask for the same `once` result
BOTH = '''
import os, socket, time
from pathlib import Path

from mocks.fake_xarm_controller import ALL_PORTS
from tests.run_once import once

RENDEZVOUS = Path(os.environ["RENDEZVOUS"])


def _make(folder):
    with open(RENDEZVOUS / "made", "a") as f:
        f.write(os.environ["PYTEST_XDIST_WORKER"] + "\\n")
    (folder / "data.txt").write_text("made once")
    return {"by": os.environ["PYTEST_XDIST_WORKER"]}


def test_both_workers_hold_the_fixed_ports_at_once(tmp_path_factory):
    me = os.environ["PYTEST_XDIST_WORKER"]
    socks = []
    for port in ALL_PORTS:
        s = socket.socket()
        s.bind(("127.0.0.20", port))
        s.listen(1)
        socks.append(s)
    (RENDEZVOUS / me).write_text("bound")
    deadline = time.monotonic() + 60
    while len([p for p in RENDEZVOUS.iterdir() if p.name.startswith("gw")]) < 2:
        assert time.monotonic() < deadline, "the other worker never bound its ports"
        time.sleep(0.05)
    value, folder = once(tmp_path_factory, "shared", _make)
    assert (folder / "data.txt").read_text() == "made once" and value["by"] in ("gw0", "gw1")
    for s in socks:
        s.close()
'''

CONFTEST = '''
from tests.conftest import pytest_configure, pytest_terminal_summary, pytest_testnodedown  # noqa: F401
'''


def test_two_workers_bind_the_same_fixed_ports_and_share_work_made_once(tmp_path):
    pytest.importorskip("xdist")
    (tmp_path / "test_both.py").write_text(BOTH)
    (tmp_path / "conftest.py").write_text(CONFTEST)
    rendezvous = tmp_path / "rendezvous"
    rendezvous.mkdir()
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
               RENDEZVOUS=str(rendezvous))
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-n", "2", "--dist", "each",
                        "test_both.py"], cwd=tmp_path, env=env, capture_output=True, text=True,
                       timeout=240)
    out = r.stdout + r.stderr
    assert r.returncode == 0 and "2 passed" in r.stdout, out
    assert "xdist: each of the 2 workers ran in a network namespace of its own" in r.stdout, out
    made = (rendezvous / "made").read_text().split()
    assert len(made) == 1 and made[0] in ("gw0", "gw1"), made   # one worker made it; the other read it
