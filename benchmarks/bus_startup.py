"""Start-up time to a clear one-line error: a missing hub, a taken hub port, wrong credentials.

For each case: the bus join alone (in this process, `bus.rendezvous.join`), and the whole CLI command a user
types (a fresh `python -m blightscout.cli` process: interpreter start, imports, config, then the error).
`python -m benchmarks bus_startup [--repeat N]`.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks.common import print_table
from bus.rendezvous import BusStartError, join
from bus.session import AuthConfig, BusConfig

ROOT = Path(__file__).resolve().parents[1]


def _join_error_s(cfg: BusConfig, role: str) -> tuple[float, str]:
    t0 = time.perf_counter()
    try:
        join(cfg, role).session.close()
    except BusStartError as e:
        return time.perf_counter() - t0, str(e)
    raise AssertionError(f"{role} join on {cfg.hub} did not fail")


def _cli_error_s(args: list[str]) -> tuple[float, str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "blightscout.cli", *args], capture_output=True, text=True, env=env,
                       cwd=ROOT, timeout=300)
    elapsed = time.perf_counter() - t0
    lines = r.stderr.strip().splitlines()
    assert r.returncode != 0 and len(lines) == 1, r.stdout + r.stderr
    return elapsed, lines[0]


def main(argv: list[str]) -> None:
    ap = argparse.ArgumentParser(prog="python -m benchmarks bus_startup")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix="bus-startup-"))
    users = tmp / "users.txt"
    users.write_text("blight:right\n")
    held = join(BusConfig(hub="tcp/127.0.0.1:0"), "private")               # a taken port
    auth_hub = join(BusConfig(hub="tcp/127.0.0.1:0", mode="router", listen=[],
                              auth=AuthConfig(dictionary_file=str(users))), "private")
    gone = join(BusConfig(hub="tcp/127.0.0.1:0"), "private")
    missing = gone.hub
    gone.session.close()                                                  # nothing listens there now
    cases = {
        "missing hub": (BusConfig(hub=missing), "member",
                        ["inspect", "--drivers", "attach", "--out", str(tmp), "--set", f"bus.hub={missing}"]),
        "taken hub port": (BusConfig(hub=held.hub), "hub",
                           ["drivers", "--hub", "--set", f"bus.hub={held.hub}", "--set", "drivers.arm=simulated"]),
        "wrong credentials": (BusConfig(hub=auth_hub.hub, mode="client", listen=[],
                                        auth=AuthConfig(user="blight", password="wrong")), "member",
                              ["inspect", "--drivers", "attach", "--out", str(tmp), "--set", f"bus.hub={auth_hub.hub}",
                               "--set", "bus.mode=client", "--set", "bus.listen=[]", "--set", "bus.auth.user=blight",
                               "--set", "bus.auth.password=wrong"]),
    }
    rows = []
    try:
        for name, (cfg, role, cli) in cases.items():
            joins = [_join_error_s(cfg, role) for _ in range(args.repeat)]
            clis = [_cli_error_s(cli) for _ in range(args.repeat)]
            rows.append([name, f"{sorted(t for t, _ in joins)[len(joins) // 2] * 1e3:.0f}",
                         f"{sorted(t for t, _ in clis)[len(clis) // 2]:.2f}", clis[0][1][:110]])
    finally:
        held.session.close()
        auth_hub.session.close()
    print_table("time to a one-line error (median)", ["case", "join ms", "CLI s", "the line"], rows,
                packages=["eclipse-zenoh"])
