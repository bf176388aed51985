"""Every bad input and failure the CLI meets is one line on stderr, with the documented exit status, and no
traceback (without -v).

An input refused while it is read (a flag, the setup file, a recording, a model, a run directory) is checked
through the CLI's main() in this process, its output captured at the file descriptors (`_main`): a process of
its own adds only the interpreter's start-up there (seconds each on a busy 2-core machine). The cases whose
behaviour is the process's (the devices' threads and the arm's stop at exit: a serial port, an unreachable
arm; the traceback of -v) run the real `blightscout` command in its own process (`_cli`)."""
from __future__ import annotations

import contextlib
import json
import logging
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from blightscout.errors import EXIT_FAILED, EXIT_USAGE, error_line

ROOT = Path(__file__).resolve().parents[2]
SMALL = ["--set", "workspace.n_samples=20000", "--set", "sim.width=160", "--set", "sim.height=120", "--views", "2"]


def _free_hub() -> list[str]:
    from tests.conftest import free_port

    return ["--set", f"bus.hub='tcp/127.0.0.1:{free_port()}'"]


@pytest.fixture(scope="module", autouse=True)
def _one_cache_dir(tmp_path_factory):
    """One BLIGHTSCOUT_CACHE_DIR for the module's commands: the first inspect builds the reachability map
    (workspace.n_samples=20000, about 7 s on a busy 2-core machine) and the others read it; the cache is not
    what these tests test. Outside each test's own directory, so "no runs/ left" still sees only the run."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("BLIGHTSCOUT_CACHE_DIR", str(tmp_path_factory.mktemp("cli_errors_cache")))
        yield


#: for the tests whose command reaches the robot model (inspect, drivers): the kernels compiled once in-process
#: (tests/conftest.py warm_kernels), so the subprocess loads them instead of compiling inside its timeout
warm = pytest.mark.usefixtures("warm_kernels")


def _cli(tmp_path: Path, *argv: str, timeout: float = 180) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, "-m", "blightscout.cli", *argv], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=timeout)


#: an in-process case's bound (the subprocess cases have _cli's timeout)
in_process = pytest.mark.timeout(180)


@contextlib.contextmanager
def _root_logger_of_its_own():
    """The root logger without pytest's capture handler while main() runs, so that main's
    logging.basicConfig puts its warnings on stderr as in the real command (and _one_error_line sees them)."""
    root = logging.getLogger()
    handlers, level = root.handlers[:], root.level
    root.handlers = []
    try:
        yield
    finally:
        for h in root.handlers:
            h.close()
        root.handlers = handlers
        root.setLevel(level)


def _main(capfd: pytest.CaptureFixture, cwd: Path, *argv: str) -> subprocess.CompletedProcess:
    """`blightscout *argv` through blightscout.cli.main in this process, in cwd: its status (an argparse
    usage error's too) and everything written to file descriptors 1 and 2 (Python's and C libraries')."""
    from blightscout.cli import main

    capfd.readouterr()
    with pytest.MonkeyPatch.context() as mp, _root_logger_of_its_own():
        mp.chdir(cwd)
        try:
            status = main(list(argv))
        except SystemExit as e:
            status = e.code if isinstance(e.code, int) else EXIT_USAGE
    out, err = capfd.readouterr()
    return subprocess.CompletedProcess(["blightscout", *argv], status, out, err)


def _one_error_line(r: subprocess.CompletedProcess, status: int, *needles: str) -> str:
    err = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == status, (r.returncode, r.stdout[-2000:], r.stderr[-2000:])
    assert len(err) == 1, r.stderr
    assert "Traceback" not in r.stdout + r.stderr
    for n in needles:
        assert n in err[0], (n, err[0])
    return err[0]


@pytest.fixture
def files(tmp_path):
    (tmp_path / "empty.mcap").write_bytes(b"")
    (tmp_path / "corrupt.mcap").write_bytes(bytes(range(256)) * 8)
    (tmp_path / "text.mcap").write_text("hello\n")
    (tmp_path / "bad.yaml").write_text("markers: [oops\n")
    (tmp_path / "bad.toml").write_text("[run\nviews=")
    (tmp_path / "cfgdir").mkdir()
    return tmp_path


@in_process
def test_config_given_a_directory(files, capfd):
    _one_error_line(_main(capfd, files, "inspect", "--config", "cfgdir"), EXIT_USAGE, "cfgdir", "is a directory",
                    ".toml")


@in_process
def test_config_not_valid_toml(files, capfd):
    _one_error_line(_main(capfd, files, "inspect", "--config", "bad.toml"), EXIT_USAGE, "bad.toml", "not valid TOML")


@in_process
def test_hub_port_out_of_range(files, capfd):
    r = _main(capfd, files, "inspect", "--set", "bus.hub='tcp/127.0.0.1:99999'")
    _one_error_line(r, EXIT_USAGE, "[bus]", "99999", "out of range")


@warm
@in_process
def test_bad_ground_truth_yaml_leaves_no_empty_run_directory(files, capfd):
    r = _main(capfd, files, "inspect", *SMALL, "--out", "runs/day1", "--set", "scene.ground_truth='bad.yaml'")
    _one_error_line(r, EXIT_USAGE, "[scene] ground_truth", "bad.yaml", "not valid YAML")
    assert not (files / "runs").exists()        # nor the parents this run made
    (files / "kept").mkdir()
    r = _main(capfd, files, "inspect", *SMALL, "--out", "kept", "--set", "scene.ground_truth='bad.yaml'")
    _one_error_line(r, EXIT_USAGE, "bad.yaml")
    assert (files / "kept").is_dir() and not list((files / "kept").iterdir())   # the user's own: kept


@pytest.mark.parametrize("argv, blamed", [
    (["inspect", "--views", "-1"], "--views: [run]: viewpoints: must be >= 1, got -1"),
    (["inspect", "--set", "run.viewpoints=abc"], "--set run.viewpoints: [run].viewpoints: expected an integer"),
    (["inspect", "--speed-scale", "0"], "--speed-scale: [run]: speed_scale"),
    (["experiment", "--views", "0", "--out", "exp"], "--views: [run]: viewpoints: must be >= 1, got 0"),
    (["config", "show", "--set", "sim.tree=9"], "--set sim.tree: [sim]: tree"),
])
@in_process
def test_a_bad_flag_value_is_blamed_on_the_flag(files, argv, blamed, capfd):
    line = _one_error_line(_main(capfd, files, *argv), EXIT_USAGE, blamed)
    assert "sim_default.toml" not in line
    assert not (files / "runs").exists() and not (files / "exp").exists()     # nothing started


@in_process
def test_a_bad_value_in_the_file_is_reported_when_a_flag_overrides_it(files, capfd):
    (files / "views.toml").write_text("[run]\nviewpoints = 'many'\n")
    r = _main(capfd, files, "inspect", "--config", "views.toml", "--views", "3")
    _one_error_line(r, EXIT_USAGE, "views.toml: [run].viewpoints: expected an integer, got 'many'")
    assert not (files / "runs").exists()


@pytest.mark.parametrize("name", ["empty.mcap", "corrupt.mcap", "text.mcap"])
@in_process
def test_replay_of_a_file_that_is_not_a_recording(files, name, capfd):
    r = _main(capfd, files, "replay", name, *_free_hub())
    _one_error_line(r, EXIT_USAGE, name, "not a readable", "blightscout recover")


@pytest.mark.parametrize("name", ["empty.mcap", "corrupt.mcap", "text.mcap"])
@in_process
def test_view_save_of_a_file_that_is_not_a_recording_writes_no_rrd(files, name, capfd):
    r = _main(capfd, files, "view", name, "--save", "out.rrd")
    _one_error_line(r, EXIT_USAGE, name, "not a readable")
    assert not list(files.glob("*.rrd")) and not list(files.glob(".*.rrd")), "no partial .rrd left behind"


@pytest.mark.parametrize("name", ["empty.mcap", "corrupt.mcap"])
@in_process
def test_info_of_a_file_that_is_not_a_recording(files, name, capfd):
    r = _main(capfd, files, "info", name)
    assert r.returncode == EXIT_USAGE and r.stdout == "" and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert name in r.stderr and "Traceback" not in r.stderr


@pytest.mark.parametrize("target, needle", [("nope", "no such run directory"),
                                            ("cfgdir", "not a blightscout run directory")])
@in_process
def test_resume_of_a_directory_that_is_not_a_run(files, target, needle, capfd):
    _one_error_line(_main(capfd, files, "inspect", "--resume", target), EXIT_USAGE, target, needle)


@warm
@pytest.mark.slow
def test_nonexistent_serial_port_names_the_port(files):
    r = _cli(files, "drivers", *_free_hub(), "--set", "drivers.arm='simulated'", "--set", "drivers.trigger='serial'",
             "--set", "drivers.cameras='harvesters'", "--set", "trigger.port='/dev/ttyNOPE'",
             "--set", "scene.roi_min_m=[0,0,0]", "--set", "scene.roi_max_m=[1,1,1]")
    _one_error_line(r, EXIT_FAILED, "/dev/ttyNOPE", "trigger board")


@warm
@pytest.mark.slow
def test_unreachable_arm_is_one_line_without_a_spurious_stop_error(files):
    r = _cli(files, "inspect", *SMALL, *_free_hub(), "--out", "runs", "--set", "drivers.arm='xarm'",
             "--set", "arm.ip='127.0.3.251'")
    line = _one_error_line(r, EXIT_FAILED, "127.0.3.251", "cannot connect")
    assert "stopping the arm" not in r.stdout + r.stderr, line
    assert not (files / "runs").exists()          # nothing ran: no empty run directory marked failed


@pytest.mark.slow
def test_verbose_shows_the_traceback(files):
    r = _cli(files, "-v", "replay", "corrupt.mcap", *_free_hub())
    assert r.returncode == EXIT_USAGE and "Traceback" in r.stderr
    assert r.stderr.strip().splitlines()[-1].startswith("blightscout replay: ")


# ---- the classification itself (no subprocess) -------------------------------------------------------------
def test_error_line_classifies_by_type_without_importing_libraries():
    from blightscout.config_loader import ConfigError

    assert error_line(ConfigError("f.toml: [run] views: unknown key")) == \
        ("config error: f.toml: [run] views: unknown key", EXIT_USAGE)
    assert error_line(IsADirectoryError(21, "Is a directory", "/tmp/x")) == \
        ("/tmp/x: Is a directory (a file is expected here, not a directory)", EXIT_USAGE)
    assert error_line(PermissionError(13, "Permission denied", "/dev/ttyUSB0"))[1] == EXIT_FAILED
    assert error_line(KeyboardInterrupt()) == ("interrupted", 130)
    from blightscout.stop import StopSignalled

    assert error_line(StopSignalled(signal.SIGTERM)) == \
        ("interrupted: stopped by SIGTERM (kill, systemd or a closed session)", 143)
    assert error_line(StopSignalled(signal.SIGINT)) == ("interrupted: stopped by the operator (Ctrl-C)", 130)
    line, status = error_line(ValueError("multi\n  line"))
    assert status == EXIT_FAILED and line.startswith("internal error: ValueError: multi line") and "-v" in line


def test_decoding_errors_of_libraries_name_the_input_file():
    import yaml
    from mcap.exceptions import InvalidMagic

    line, status = error_line(InvalidMagic(b"12345678"), context="x.mcap")
    assert status == EXIT_USAGE and line.startswith("not a readable MCAP file: x.mcap: ")
    try:
        yaml.safe_load("a: [b")
    except yaml.YAMLError as e:
        line, status = error_line(e, context="gt.yaml")
    assert status == EXIT_USAGE and "gt.yaml" in line and "\n" not in line


@warm
@pytest.mark.slow
def test_inspect_with_a_missing_serial_port_leaves_no_empty_run(files):
    r = _cli(files, "inspect", *SMALL, *_free_hub(), "--out", "runs", "--set", "drivers.arm='simulated'",
             "--set", "drivers.trigger='serial'", "--set", "drivers.cameras='harvesters'",
             "--set", "perception.detector='none'",          # real cameras refuse the SIMULATED oracle first
             "--set", "trigger.port='/dev/ttyNOPE'", "--set", "scene.roi_min_m=[-0.6,-1.4,0.1]",
             "--set", "scene.roi_max_m=[0.6,-0.6,2.0]")
    _one_error_line(r, EXIT_FAILED, "/dev/ttyNOPE")
    assert not (files / "runs").exists()          # found while setting up: nothing to keep or resume


@warm
@pytest.mark.slow
@pytest.mark.parametrize("model", ["bad.onnx", "missing.onnx"])
@in_process
def test_inspect_with_a_wrong_model_leaves_no_empty_run(files, model, capfd):
    (files / "bad.onnx").write_bytes(bytes(range(256)) * 20)
    r = _main(capfd, files, "inspect", *SMALL, *_free_hub(), "--out", "runs", "--set", "perception.detector='yolo'",
             "--set", f"perception.yolo.model_path='{model}'")
    _one_error_line(r, EXIT_USAGE, model)
    assert not (files / "runs").exists()


@warm
@pytest.mark.slow
@in_process
def test_resume_with_a_config_whose_tree_box_is_not_the_maps_is_refused(files, capfd):
    """A resume under another scene would integrate a different tree into the saved map."""
    import numpy as np

    from blightscout.config import load_config
    from blightscout.run_journal import RunJournal
    from blightscout.rundir import RunOwner
    from pipeline.inspection import ViewRecord
    from pipeline.mapping.config import MapConfig
    from pipeline.mapping.grid import SemanticOccupancyGrid

    run_dir = files / "run"
    owner = RunOwner(run_dir).lock()
    owner.begin(fresh=True, first_viewpoint=0)
    owner.end("interrupted", "stopped by the operator (Ctrl-C)")
    owner.release()
    (run_dir / "config.toml").write_text(load_config(None, {"workspace": {"n_samples": 20000}}).to_toml())
    grid = SemanticOccupancyGrid([-0.2, -0.2, 0.0], [0.2, 0.2, 0.4], MapConfig(resolution_m=0.05))
    RunJournal(run_dir).commit(ViewRecord(viewpoint=0, T_map_cam=np.eye(4)), [], grid, 0.0)
    r = _main(capfd, files, "inspect", "--resume", "run", *_free_hub())
    _one_error_line(r, EXIT_USAGE, "--resume", "its map covers the box", "config.toml")
    st = json.loads((run_dir / "run.json").read_text())
    assert st["state"] == "failed" and st["next_viewpoint"] == 1 and len(st["segments"]) == 2
