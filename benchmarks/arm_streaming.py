"""Servo-mode streaming jitter of XArmDriver + the real xarm-python-sdk against the fake controller.

`python -m benchmarks arm_streaming [--rates 100,250] [--duration 2.0]`

Per rate: send lateness against the absolute deadlines (p50/p99/max), SDK call round-trip time
(p50/p99), and whether every sample arrived at the fake (from its command log). Goal: p99 jitter < 2 ms at
250 Hz. The fake controller runs in the same process (SIMULATED control box on a loopback address; binding
port 502 needs root), so its socket threads compete with the stream for the GIL: a pessimistic setup
compared with a real control box on the network. The 1-minute load average is printed with each row:
on a shared machine other processes' load dominates the tail.
"""
from __future__ import annotations

import argparse
import os

import numpy as np

from benchmarks.common import print_table

HEADER = ["what", "rate_hz", "samples", "arrived", "jitter_p50_ms", "jitter_p99_ms", "jitter_max_ms",
          "call_p50_ms", "call_p99_ms", "load_1min", "goal"]


def streaming_rows(rates_hz: tuple[float, ...] = (250.0,), duration_s: float = 2.0) -> list[list]:
    """One row per stream rate (see HEADER), or one row saying why the fake could not be started."""
    from drivers.joint_motion import point_to_point
    from drivers.xarm_arm import XArmConfig, XArmDriver
    from mocks.fake_xarm_controller import FakeControllerBindError, FakeXArmController
    from robot_model.xarm6 import XARM6_LIMITS

    rows: list[list] = []
    for rate in rates_hz:
        try:
            fake = FakeXArmController.on_free_loopback()
        except FakeControllerBindError as e:
            return [["servo stream vs fake xArm (simulated)", rate, 0, "-", "-", "-", "-", "-", "-", "-",
                     f"skipped: {e}"]]
        drv = XArmDriver(XArmConfig(ip=fake.host, stream_rate_hz=rate, watchdog_cycles=50))
        try:
            drv.connect()
            q0 = drv.read_state().q
            # A back-and-forth joint move of about duration_s at moderate speed.
            delta = np.array([0.8, 0.3, -0.3, 0.4, 0.3, -0.6])
            dt = 1.0 / rate
            jitter, latency, n, arrived = [], [], 0, 0
            t_total = 0.0
            sign = 1.0
            while t_total < duration_s:
                start = drv.read_state().q
                goal = q0 + (delta if sign > 0 else 0.0)
                traj = point_to_point(start, goal, XARM6_LIMITS, dt_s=dt, velocity_scale=0.6)
                fake.clear_logs()
                res = drv.execute(traj)
                if not res.ok:
                    raise RuntimeError(f"benchmark move failed: {res.fault} {res.message}")
                jitter.append(res.send_jitter_s)
                latency.append(res.call_latency_s)
                n += res.samples_sent
                arrived += sum(1 for r in fake.servo_log() if r.accepted)
                t_total += traj.duration_s
                sign = -sign
            j = np.concatenate(jitter) * 1e3
            c = np.concatenate(latency) * 1e3
            p99 = float(np.percentile(j, 99))
            goal = ("p99 < 2 ms: met" if p99 < 2.0 else "p99 < 2 ms: MISSED") if rate >= 250 else "-"
            rows.append(["servo stream vs fake xArm (simulated)", rate, n, arrived,
                         float(np.percentile(j, 50)), p99, float(j.max()),
                         float(np.percentile(c, 50)), float(np.percentile(c, 99)), os.getloadavg()[0], goal])
        finally:
            drv.disconnect()
            fake.stop()
    return rows


def metric_rows(rates_hz: tuple[float, ...] = (250.0,), duration_s: float = 2.0) -> list[list]:
    """The same measurement as rows [metric, value, unit, notes] (the layout of `benchmarks motion`)."""
    out: list[list] = []
    for r in streaming_rows(rates_hz, duration_s):
        rate, n = r[1], r[2]
        if n == 0:
            out.append([f"servo stream jitter at {rate:g} Hz", float("nan"), "ms", r[-1]])
            continue
        note = f"XArmDriver + SDK -> fake controller (simulated), {n} samples, load {r[9]:.1f}"
        out.append([f"servo stream jitter at {rate:g} Hz, p50", r[4], "ms", note])
        out.append([f"servo stream jitter at {rate:g} Hz, p99", r[5], "ms", r[10]])
        out.append([f"servo-j call round trip at {rate:g} Hz, p99", r[8], "ms", ""])
    return out


def main(argv: list[str]) -> None:
    ap = argparse.ArgumentParser(prog="python -m benchmarks arm_streaming", description=__doc__.splitlines()[0])
    ap.add_argument("--rates", default="100,250", help="comma-separated stream rates in Hz (100-250)")
    ap.add_argument("--duration", type=float, default=2.0, help="seconds streamed per rate")
    args = ap.parse_args(argv)
    rates = tuple(float(r) for r in args.rates.split(","))
    print_table("arm streaming: XArmDriver + xarm-python-sdk -> fake controller", HEADER,
                streaming_rows(rates, args.duration), packages=["xarm-python-sdk", "ruckig"])
