"""CLI smoke tests: every verb has --help, unbuilt verbs say so and fail, config errors are one line."""
from __future__ import annotations

import subprocess
import sys

import pytest

from blightscout.cli import COMMANDS, build_parser, main


@pytest.mark.parametrize("verb", sorted(COMMANDS))
def test_every_verb_has_help(verb, capsys):
    with pytest.raises(SystemExit) as e:
        build_parser().parse_args([verb, "--help"])
    assert e.value.code == 0
    assert verb in capsys.readouterr().out


def test_no_verb_prints_help_and_fails(capsys):
    assert main([]) == 2
    assert "inspect" in capsys.readouterr().out


def test_config_error_is_one_line(tmp_path, capsys):
    f = tmp_path / "bad.toml"
    f.write_text("[run]\nviewpionts = 3\n")
    assert main(["inspect", "--config", str(f)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bad.toml" in err[0] and "viewpionts" in err[0]


def test_console_entry_point_runs_as_module():
    r = subprocess.run([sys.executable, "-m", "blightscout.cli", "--help"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and "blightscout" in r.stdout
