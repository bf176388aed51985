"""The recorded session shipped for the tests: a short simulated inspection, small enough to commit.

`replay_session.mcap` was recorded by `python -m tests.data.replay_session` (the embedded simulated setup
with the overrides below: benchmark tree 3, 4 viewpoints, 256x192 images, the pure simulated arm; the per-view semantic clouds are
not recorded, to keep the file small), and
`replay_session_metrics.csv` is that run's metrics.csv. The replay tests run the loop over
`blightscout replay replay_session.mcap --serve` with the same overrides and expect the same map and metrics.
Regenerate both after a change of the message layout or of the pipeline's results.
"""
from __future__ import annotations

import shutil
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
RECORDING = HERE / "replay_session.mcap"
METRICS = HERE / "replay_session_metrics.csv"
OVERRIDES = {
    "run": {"viewpoints": 4, "planner": "semantic"},
    "sim": {"tree": 3, "width": 256, "height": 192},
    "recorder": {"exclude": ["pipeline/perception/cloud"]},   # the biggest channel, not needed to replay
    "drivers": {"arm": "simulated"},
    "workspace": {"n_samples": 20000},
}


def main() -> int:
    from blightscout.app import run_inspection
    from blightscout.config import load_config

    with tempfile.TemporaryDirectory() as d:
        r = run_inspection(load_config(None, OVERRIDES), Path(d) / "run", progress=False, on_fault=None)
        if r.state != "completed":
            print(f"the recording run did not complete: {r.reason}", file=sys.stderr)
            return 1
        shutil.copy(Path(d) / "run" / "recording.mcap", RECORDING)
        shutil.copy(Path(d) / "run" / "metrics.csv", METRICS)
    print(f"wrote {RECORDING} ({RECORDING.stat().st_size / 1e6:.2f} MB) and {METRICS}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
