"""The experiment's runs as Ray tasks (`blightscout experiment --backend ray`): a local Ray by default, a
cluster with `--address`.

Each run is one Ray task with one CPU, in a fresh Ray worker process that exits after it (`max_calls=1`, as
the process pool's `maxtasksperchild=1`: a run's Zenoh sessions and compiled state never outlive it; Ray
starts its workers as new interpreters, never by forking the driver). The run is on its own private bus (hub
port 0, `bus.rendezvous`), writes into a temporary directory on the worker's node and returns that
directory as a tar archive, which the driver unpacks into the run's directory of the experiment
(`<out>/tree<T>/<planner>/run_<R>/`, renamed into place only when complete). So a cluster needs no shared
file system: only the same blightscout (and the `--config` file, at the same path) on every node. The
inspection itself is the one the process pool runs, with the same config and seed, so its metrics.csv is
byte-identical to the process pool's (tests/blightscout/test_experiment_ray.py).
"""
from __future__ import annotations

import io
import shutil
import tarfile
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from blightscout.experiment_worker import run_one

RAY_HINT = "--backend ray needs Ray: pip install 'blightscout[ray]' (or the process pool: --backend process)"


def ray_available() -> bool:
    """Whether Ray can be imported here (without importing it)."""
    import importlib.util

    return importlib.util.find_spec("ray") is not None


def import_ray() -> Any:
    """The ray module, or ModuleNotFoundError whose message is the one line the CLI prints."""
    try:
        import ray
    except ModuleNotFoundError:
        raise ModuleNotFoundError(RAY_HINT, name="ray") from None
    return ray


def run_packed(config_path: str | None, overrides: dict, run_name: str, row: dict | None = None
               ) -> tuple[str, bytes]:
    """Ray task body: one inspection (with `row`: one SIMULATED row, experiment_worker.run_one) into a temporary
    `run_name` directory; (final state, the directory as an uncompressed tar archive whose top entry is
    `run_name`)."""
    with tempfile.TemporaryDirectory(prefix="blightscout-ray-") as tmp:
        run_dir = Path(tmp) / run_name
        run_dir.mkdir()
        state = run_one(config_path, overrides, str(run_dir), row)
        (run_dir / "run.lock").unlink(missing_ok=True)   # the run's own lock, meaningless elsewhere
        for lock in run_dir.glob("trees/*/run.lock"):       # a row's trees' own locks
            lock.unlink()
        buf = io.BytesIO()
        with tarfile.open(fileobj=buf, mode="w") as tar:
            tar.add(run_dir, arcname=run_name)
        return state, buf.getvalue()


def unpack_run(archive: bytes, run_dir: Path) -> None:
    """Put a run's archive at `run_dir`: unpacked beside it first, then renamed into place, so an
    interrupted unpack never looks like a finished run."""
    staging = Path(tempfile.mkdtemp(prefix=f".{run_dir.name}-", dir=run_dir.parent))
    try:
        with tarfile.open(fileobj=io.BytesIO(archive), mode="r") as tar:
            tar.extractall(staging, filter="data")      # no absolute paths, links or devices
        if run_dir.exists():
            shutil.rmtree(run_dir)
        (staging / run_dir.name).rename(run_dir)
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def run_on_ray(todo: list[tuple[Any, dict, Path]], config_path: str | None, jobs: int,
               address: str | None = None) -> Iterator[tuple[Any, str]]:
    """Run each (spec, overrides, run directory) of `todo` as a Ray task; yields (spec, state) as runs end.

    A Ray already initialised in this process is used as it is (and left running); otherwise this starts a
    local one with `jobs` CPUs, or joins the cluster at `address` ("auto" finds a local one), and shuts it
    down afterwards. A run that raises yields "failed: ..." without losing the others."""
    ray = import_ray()
    own = not ray.is_initialized()
    if own:
        if address:
            ray.init(address=address, include_dashboard=False, log_to_driver=False)
        else:
            ray.init(num_cpus=max(1, jobs), include_dashboard=False, log_to_driver=False)
    try:
        task = ray.remote(num_cpus=1, max_calls=1, max_retries=0)(run_packed)
        config = str(Path(config_path).resolve()) if config_path else None
        from blightscout.experiment_spec import row_args

        pending = {task.remote(config, ov, d.name, row_args(spec)): (spec, d) for spec, ov, d in todo}
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            spec, d = pending.pop(ready[0])
            try:
                state, archive = ray.get(ready[0])
                unpack_run(archive, d)
            except Exception as e:  # noqa: BLE001 - one failed run must not lose the others
                state = f"failed: {type(e).__name__}: {str(e).strip().splitlines()[-1] if str(e).strip() else ''}"
            yield spec, state
    finally:
        if own:
            ray.shutdown()
