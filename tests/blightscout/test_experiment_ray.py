"""`--backend ray`: a tiny experiment on a local Ray (2 CPUs) gives the process pool's runs byte for byte, each
run on its own bus and in its own directory, and a second call resumes (runs nothing again)."""
from __future__ import annotations

import pytest

from blightscout.experiment import RunSpec, run_experiment

TINY = {"workspace": {"n_samples": 20000}, "sim": {"width": 256, "height": 192, "time_scale": 0.0}}


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_ray_backend_reproduces_the_process_pool_and_resumes(tmp_path):
    ray = pytest.importorskip("ray")
    specs = [RunSpec(tree=0, planner="volumetric", run=r, seed=1000 + r) for r in range(2)]
    pool_out, ray_out = tmp_path / "pool", tmp_path / "ray"
    pool = run_experiment(specs, pool_out, 2, None, 2, TINY)
    assert [st for _, st in pool] == ["completed", "completed"], pool
    ray.init(num_cpus=2, include_dashboard=False)
    try:
        first = run_experiment(specs, ray_out, 2, None, 2, TINY, backend="ray")
        again = run_experiment(specs, ray_out, 2, None, 2, TINY, backend="ray")
    finally:
        ray.shutdown()
    assert sorted(st for _, st in first) == ["completed", "completed"], first
    assert [st for _, st in again] == ["completed (earlier)"] * 2
    for s in specs:
        a = (s.directory(pool_out) / "metrics.csv").read_bytes()
        b = (s.directory(ray_out) / "metrics.csv").read_bytes()
        assert len(a.decode().splitlines()) > 1 and a == b, s
        assert not (s.directory(ray_out) / "run.lock").exists()
    # the two seeds' runs differ: the byte comparison above compares runs that could differ
    assert (specs[0].directory(ray_out) / "metrics.csv").read_bytes() != \
        (specs[1].directory(ray_out) / "metrics.csv").read_bytes()


def test_unknown_backend_is_refused(tmp_path):
    with pytest.raises(ValueError, match="backend"):
        run_experiment([RunSpec(0, "volumetric", 0, 0)], tmp_path, 2, None, 1, backend="dask")


def test_without_ray_the_command_says_so_in_one_line(tmp_path, monkeypatch, capsys):
    import blightscout.experiment_ray as er
    from blightscout.cli import main

    monkeypatch.setattr(er, "ray_available", lambda: False)
    assert main(["experiment", "--backend", "ray", "--out", str(tmp_path / "x")]) == 2
    out = capsys.readouterr().out.strip().splitlines()
    assert out == [er.RAY_HINT] and not (tmp_path / "x").exists()
