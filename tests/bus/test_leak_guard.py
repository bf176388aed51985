"""The conftest guard fails a test that leaks a Zenoh session (instead of pytest hanging after 'passed')."""
from __future__ import annotations

import pathlib
import shutil

ROOT = pathlib.Path(__file__).resolve().parents[2]


def test_a_leaked_session_fails_the_test_that_leaked_it(pytester, monkeypatch):
    monkeypatch.setenv("PYTHONPATH", str(ROOT))
    shutil.copy(ROOT / "tests" / "conftest.py", pytester.path / "conftest.py")
    pytester.makepyfile(test_leaky="""
        from bus.session import BusConfig, open_session

        def test_leaks():
            s = open_session(BusConfig(hub="tcp/127.0.0.1:0", listen=[]), role="hub")
            s.declare_subscriber("x/**", lambda sample: None)

        def test_clean():
            open_session(BusConfig(hub="tcp/127.0.0.1:0", listen=[]), role="hub").close()
    """)
    result = pytester.runpytest_subprocess("-q", "-p", "no:cacheprovider", timeout=60)
    result.assert_outcomes(passed=2, errors=1)
    result.stdout.fnmatch_lines(["*test_leaks leaked 1 Zenoh session*"])
