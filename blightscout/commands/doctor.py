"""`blightscout doctor`: check a setup before a run, one line per check: OK, or what to fix.

Checks: the arm answers on its address and reports no error, the trigger board answers `i` with `ih`, both
cameras are found with the configured serial numbers, the calibration files load and agree, the ROI and
ground truth are valid, disk space for recordings, the clock, and the reachability map cache. With the
embedded simulation default the same checks run against the fake devices (started for the check), so the
command itself is exercised without hardware.
"""
from __future__ import annotations

import argparse
import contextlib
import datetime as dt
import shutil
import socket
import time
from collections.abc import Callable
from pathlib import Path

from blightscout.commands.common import config_from_args

OK, WARN, FAIL = "OK", "WARN", "FAIL"


def _check(name: str, fn: Callable[[], tuple[str, str]], results: list) -> None:
    t0 = time.perf_counter()
    try:
        status, text = fn()
    except Exception as e:  # noqa: BLE001 - every failure becomes one line
        status, text = FAIL, f"{type(e).__name__}: {e}"
    results.append((status, name, text, time.perf_counter() - t0))
    print(f"  [{status:4s}] {name:14s} {text}", flush=True)


def run(args: argparse.Namespace) -> int:
    from blightscout.app import build_scene, cache_dir, resolve_arm_kind, stereo_model_for

    cfg = config_from_args(args)
    d = cfg.drivers
    print(f"blightscout doctor: {cfg.source} (arm={d.arm}, trigger={d.trigger}, cameras={d.cameras})")
    results: list = []
    stack = contextlib.ExitStack()
    with stack:
        fake_board = None

        def arm() -> tuple[str, str]:
            kind = resolve_arm_kind(cfg)
            if kind == "simulated":
                return OK, "SIMULATED in-process arm (no controller to check)"
            host = cfg.arm.ip
            if kind == "fake-xarm":
                from blightscout.app import start_fake_controller

                host = start_fake_controller(cfg, stack).host
            with socket.create_connection((host, 502), timeout=2.0):
                pass
            from drivers.xarm_arm import XArmDriver
            from dataclasses import replace

            drv = XArmDriver(replace(cfg.arm, ip=host))
            drv.connect()
            try:
                st = drv.read_state()
            finally:
                drv.disconnect()
            sim = " (SIMULATED controller)" if kind == "fake-xarm" else ""
            if st.error_code:
                return FAIL, f"{host}: controller error C{st.error_code}: clear it on the pendant{sim}"
            return OK, f"{host}: mode {st.mode} state {st.state}, no error, joints {[round(float(v), 2) for v in st.q]}{sim}"

        def trigger() -> tuple[str, str]:
            nonlocal fake_board
            from dataclasses import replace

            from drivers.trigger_board import SerialTriggerBoard

            tcfg = cfg.trigger
            sim = ""
            if d.trigger == "fake":
                from mocks.fake_trigger_board import FakeTriggerBoard

                fake_board = stack.enter_context(FakeTriggerBoard())
                tcfg = replace(tcfg, port=fake_board.port)
                sim = " (SIMULATED microcontroller on a pty)"
            board = SerialTriggerBoard(tcfg)
            board.connect()
            try:
                ident = board.identify()
            finally:
                board.disconnect()
            return OK, f"{tcfg.port} answered {ident!r}{sim}"

        def cameras() -> tuple[str, str]:
            if d.cameras != "harvesters":
                return OK, f"fake cameras ({d.cameras}, SIMULATED): expose only when the fake board fires"
            from drivers.stereo_camera import HarvestersStereoCamera

            cam = HarvestersStereoCamera(cfg.cameras)
            cam.connect()
            cam.disconnect()
            return OK, "both cameras found and configured"

        def calibration() -> tuple[str, str]:
            sm = stereo_model_for(cfg)
            k = sm.rectified_intrinsics()
            return OK, f"{k.width}x{k.height}, rectified f {k.fx:.1f} px, baseline {sm.baseline_m * 1000:.1f} mm"

        def scene() -> tuple[str, str]:
            s = build_scene(cfg)
            gt = "no ground truth (coverage only)" if s.ground_truth is None else \
                f"ground truth {len(s.ground_truth.markers)} markers"
            return OK, f"{s.description}: ROI {s.roi_min.round(2).tolist()} -> {s.roi_max.round(2).tolist()}, {gt}"

        def disk() -> tuple[str, str]:
            out = Path(cfg.run.output_dir)
            probe = out if out.exists() else Path.cwd()
            free = shutil.disk_usage(probe).free / 1e9
            need = 2.0  # ~30 raw stereo pairs + map + plots, with margin
            status = OK if free > need else FAIL
            return status, f"{free:.1f} GB free under {probe.resolve()}" + ("" if status == OK else f" (< {need} GB)")

        def clock() -> tuple[str, str]:
            now = dt.datetime.now(dt.timezone.utc)
            if now.year < 2024:
                return FAIL, f"system clock says {now.isoformat()}: set the time (timestamps go into recordings)"
            return OK, f"{now.isoformat(timespec='seconds')} (UTC); recordings use this clock in ns"

        def workspace() -> tuple[str, str]:
            from robot_model.reachability import cache_path

            p = cache_path(cache_dir(), cfg.robot, cfg.workspace)
            if p.exists():
                return OK, f"reachability map cached at {p}"
            return WARN, f"no cached reachability map; the first run builds it ({cfg.workspace.n_samples:,} samples)" \
                         " — or run `blightscout workspace build` now"

        for name, fn in (("arm", arm), ("trigger board", trigger), ("cameras", cameras),
                         ("calibration", calibration), ("scene", scene), ("disk", disk), ("clock", clock),
                         ("workspace", workspace)):
            _check(name, fn, results)
    failed = [r for r in results if r[0] == FAIL]
    print(f"{len(results) - len(failed)}/{len(results)} checks passed" + (f"; fix: {', '.join(r[1] for r in failed)}"
                                                                         if failed else ""))
    return 1 if failed else 0
