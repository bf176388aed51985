"""CLI smoke tests: every verb has --help, unbuilt verbs say so and fail, config errors are one line."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from blightscout.cli import COMMANDS, build_parser, main

ROOT = Path(__file__).resolve().parents[2]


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


#: libraries only the work of some verbs needs (numba's kernels, the map's scipy, plots, networks, meshes)
HEAVY = ("numba", "llvmlite", "scipy", "matplotlib", "onnxruntime", "trimesh", "torch")


def test_reading_a_configuration_imports_no_kernels_and_no_heavy_library(tmp_path):
    """What every verb's start-up does (parse the options, read and check the setup: every section's options
    dataclass) imports none of HEAVY: `config show` and an inspect refused for a bad flag value, in a fresh
    interpreter (this process has them all loaded)."""
    code = ("import json, sys\nfrom blightscout.cli import main\n"
            "codes = [main(['config', 'show']), main(['inspect', '--views', '-1'])]\n"
            f"print(json.dumps([codes, sorted(m for m in {HEAVY!r} if m in sys.modules)]), file=sys.stderr)\n")
    r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=dict(os.environ, PYTHONPATH=str(ROOT)),
                       capture_output=True, text=True, timeout=120)
    codes, heavy = json.loads(r.stderr.strip().splitlines()[-1])
    assert codes == [0, 2], r.stdout[-2000:] + r.stderr[-2000:]
    assert "[run]" in r.stdout and "--views" in r.stderr, r.stdout[-2000:] + r.stderr[-2000:]
    assert heavy == [], f"reading a configuration imported {heavy}"


def _all_parsers(parser, path=()):
    """(verb path, parser) for every verb and step, depth first."""
    import argparse

    yield path, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _all_parsers(sub, (*path, name))


def test_every_verb_has_examples_and_every_option_a_default():
    """Each verb's help ends with runnable examples that fit 80 columns; each option says its default (or that
    it is required); positionals say what they are."""
    import argparse

    parsers = list(_all_parsers(build_parser()))
    assert len(parsers) > 15
    for path, p in parsers:
        name = " ".join(path) or "blightscout"
        assert p.epilog and p.epilog.startswith("examples:"), f"{name}: no examples"
        runnable = [ln.strip() for ln in p.epilog.splitlines()[1:] if ln.strip().startswith("blightscout")]
        assert runnable and all(ln.startswith("blightscout " + " ".join(path)) for ln in runnable), name
        assert all(len(ln) <= 80 for ln in p.format_help().splitlines() if "blightscout" in ln and "#" not in ln
                   and ln.startswith("  blightscout")), name
        for a in p._actions:
            if isinstance(a, (argparse._HelpAction, argparse._SubParsersAction)):
                continue
            assert a.help, f"{name} {a.dest}: no help text"
            if a.option_strings:
                assert "default" in a.help or "required" in a.help, f"{name} {a.option_strings[0]}: no default"


def test_experiment_help_says_how_many_runs_and_that_it_resumes(capsys):
    with pytest.raises(SystemExit):
        build_parser().parse_args(["experiment", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert "150 runs" in out and "resumes" in out


def test_workspace_help_names_its_steps(capsys):
    with pytest.raises(SystemExit):
        build_parser().parse_args(["--help"])
    out = capsys.readouterr().out
    assert "build / info" in out and "build / show" not in out


def test_top_level_help_experiment_help_and_readme_agree_on_the_experiment_s_planners(capsys):
    """The experiment runs the paper's three planners by default; ours (informative) only when named."""
    from pathlib import Path

    from blightscout.commands.experiment import RUN_DEFAULTS

    texts = {}
    for argv in (["--help"], ["experiment", "--help"]):
        with pytest.raises(SystemExit):
            build_parser().parse_args(argv)
        texts[" ".join(argv)] = " ".join(capsys.readouterr().out.replace("#", " ").split())
    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    texts["README"] = next(ln for ln in readme.splitlines() if ln.startswith("| `blightscout experiment`"))
    defaults = ", ".join(RUN_DEFAULTS["planners"].split(","))
    assert defaults == "baseline, volumetric, semantic"
    for where, text in texts.items():
        assert defaults in text, where
        at = text.index("informative")
        assert "only" in text[at - 30:at + 60] and "--planners" in text[at - 30:at + 60], (where, text[at - 30:])


def test_inspect_detector_help_keeps_the_default_apart_from_the_none_choice(capsys):
    """`none (default: ...)` read as "none is the default": the default comes first, each choice says what it is."""
    with pytest.raises(SystemExit):
        build_parser().parse_args(["inspect", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    text = out[out.index("--detector {oracle,model,none} "):out.index("--model FILE.onnx ")]
    assert "(default: [perception] detector, oracle)" in text and "none (default" not in text
    assert text.index("(default:") < text.index("oracle:") < text.index("model:") < text.index("none:")


def _run_into_closed_pipe(args: list[str]) -> subprocess.CompletedProcess:
    """Run the CLI with its stdout a pipe whose reader is already gone (what ``| head`` leaves once it has
    read its lines): every write to it fails with EPIPE, deterministically."""
    read_end, write_end = os.pipe()
    os.close(read_end)
    try:
        return subprocess.run([sys.executable, "-m", "blightscout.cli", *args], stdout=write_end,
                              stderr=subprocess.PIPE, text=True, timeout=120)
    finally:
        os.close(write_end)


@pytest.mark.parametrize("args, status", [(["config", "show"], 1), (["--help"], 0)])
def test_output_to_a_closed_pipe_ends_quietly(args, status):
    """``blightscout config show | head``: no "Broken pipe" error line and no "Exception ignored" at exit;
    a verb's status is 1 (Python's SIGPIPE recipe: the output was not all delivered), argparse's help keeps
    its 0 (argparse itself ignores a failed write of its messages)."""
    r = _run_into_closed_pipe(args)
    assert r.stderr == ""
    assert r.returncode == status


def test_a_broken_pipe_that_is_not_stdout_is_still_an_error_line(monkeypatch, capsys):
    """A BrokenPipeError from elsewhere (a socket to the arm whose peer left) while stdout is fine is an
    ordinary run failure: one line naming it, status 1."""
    import blightscout.commands.config_show as config_show

    def boom(args):
        raise BrokenPipeError(32, "Broken pipe")

    monkeypatch.setattr(config_show, "run", boom)
    assert main(["config", "show"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("blightscout config:") and "Broken pipe" in err[0]
