"""Same config and seed, same metrics.csv (and the same symptom instances): a short simulated inspection run
twice, byte for byte.

Each run is its own `blightscout inspect` process (as the CLI and the experiment's workers run them), on
the simulated arm played instantly: real Zenoh sessions, the simulated tree rendered (160x120), SGBM, the oracle
detector, the volumetric planner (seeded candidates, IK seeds, via points, shortcutting, OMPL seeded per
process with an iteration-limited RRTConnect, no wall-clock limits) and metrics.csv's Time on the
simulated motion clock.
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _run(out: Path, name: str) -> Path:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    cmd = [sys.executable, "-m", "blightscout.cli", "inspect", "--planner", "volumetric", "--views", "4",
           "--tree", "3", "--seed", "3", "--out", str(out), "--name", name, "--no-record",
           "--set", "workspace.n_samples=20000", "--set", "drivers.arm='simulated'", "--set", "sim.time_scale=0.0",
           "--set", "sim.width=160", "--set", "sim.height=120"]   # same bytes is plumbing: small images will do
    r = subprocess.run(cmd, cwd=out, env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    (run_dir,) = out.glob(f"*-{name}")
    return run_dir


@pytest.mark.usefixtures("warm_kernels")   # its subprocess loads the kernels, not compiles them
@pytest.mark.slow
def test_same_config_and_seed_give_a_byte_identical_metrics_csv(tmp_path):
    first, second = _run(tmp_path, "first"), _run(tmp_path, "second")
    a = (first / "metrics.csv").read_bytes()
    b = (second / "metrics.csv").read_bytes()
    for name in ("instances.csv", "instances_pr.csv", "instances_eval.json"):
        assert (first / name).read_bytes() == (second / name).read_bytes(), name
    rows = a.decode().splitlines()
    assert len(rows) == 1 + 4 * 2, rows  # 4 viewpoints x 2 GT classes: the planner and the arm really ran
    assert float(rows[-1].split(",")[1]) > 0, "Time is the executed motion time: the arm moved"
    assert len((first / "instances.csv").read_text().splitlines()) > 1, "instances were found: a non-empty match"
    assert a == b
