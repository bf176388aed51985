"""A run with an authenticated bus: the password works, and no file the run writes contains it."""
from __future__ import annotations

import logging

from blightscout.app import run_inspection
from blightscout.config import load_config
from blightscout.config_loader import merge
from tests.integration.conftest import SMALL_WORKSPACE

SECRET = "pw-7f3a9c-never-written"


def test_no_file_a_run_writes_contains_the_bus_password(tmp_path, caplog):
    users = tmp_path / "users.txt"       # the hub's dictionary: the operator's file, not the run's
    users.write_text(f"blight:{SECRET}\n")
    run_dir = tmp_path / "run"
    # 2 views of 160x120 images: what is checked is where the password goes, not the pictures
    cfg = load_config(None, merge(SMALL_WORKSPACE, {
        "run": {"viewpoints": 2}, "drivers": {"arm": "simulated"}, "sim": {"width": 160, "height": 120},
        "bus": {"auth": {"user": "blight", "password": SECRET, "dictionary_file": str(users)}}}))
    with caplog.at_level(logging.DEBUG):
        r = run_inspection(cfg, run_dir, progress=False, on_fault=None)
    assert r.state == "completed" and r.views == 2, r.reason
    files = [p for p in run_dir.rglob("*") if p.is_file()]
    assert any(p.name == "recording.mcap" for p in files) and any(p.name == "config.toml" for p in files)
    leaking = [str(p.relative_to(run_dir)) for p in files if SECRET.encode() in p.read_bytes()]
    assert not leaking, f"the bus password is written into {leaking}"
    assert 'user = "blight"' in (run_dir / "config.toml").read_text()
    assert SECRET not in caplog.text
