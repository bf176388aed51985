"""Run directories: `runs/<timestamp>-<name>/`, one per run, holding everything the run produced.

Layout (DESIGN.md): config.toml (the resolved config), recording.mcap, map.npz + map.bt/map.ot,
symptoms.csv + symptoms.json, metrics.csv, timing.csv, plots/*.png, report.html, run.json (status: what ran,
how it ended, so that `--resume` knows where to continue).
"""
from __future__ import annotations

import datetime as dt
import json
import pathlib
from typing import Any


def create_run_dir(output_dir: str | pathlib.Path, name: str, now: dt.datetime | None = None) -> pathlib.Path:
    """Create and return a new `<output_dir>/<YYYYmmdd-HHMMSS>-<name>` (suffixed -2, -3... if taken)."""
    stamp = (now or dt.datetime.now()).strftime("%Y%m%d-%H%M%S")
    safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in name) or "run"
    base = pathlib.Path(output_dir) / f"{stamp}-{safe}"
    path, n = base, 1
    while path.exists():
        n += 1
        path = base.with_name(f"{base.name}-{n}")
    path.mkdir(parents=True)
    (path / "plots").mkdir()
    return path


def write_status(run_dir: pathlib.Path, **status: Any) -> None:
    """Merge `status` into run.json (atomically: a crash never leaves half a file)."""
    f = run_dir / "run.json"
    data = json.loads(f.read_text()) if f.exists() else {}
    data.update(status)
    tmp = f.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(data, indent=2, default=str))
    tmp.replace(f)


def read_status(run_dir: pathlib.Path) -> dict:
    f = pathlib.Path(run_dir) / "run.json"
    if not f.exists():
        raise FileNotFoundError(f"{run_dir}: not a blightscout run directory (no run.json)")
    return json.loads(f.read_text())
