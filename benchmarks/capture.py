"""Capture throughput and latency through the drivers node onto the bus, at 1440x1080 with fake hardware.

The real SerialTriggerBoard talks to the fake microcontroller on a pty; FakeStereoCamera exposes on its
pulses with the synthetic PatternImageSource (1440x1080 RGB, 2 x 4.7 MB per capture); CameraService
publishes each capture (two RawImages + the StereoCapture pairing) on a loopback Zenoh bus; a client node in the
same process (the default one-process deployment) requests captures and receives them, assembled.

Rows:
- triggered: sequential camera/capture requests, as the planner issues them (one trigger each);
- continuous @ 20 Hz: the board pulsing at its maximum rate, every pair published.
Latency columns: trigger (host estimate of the pulse) -> published by the service, and -> received by the
client (decoded protobuf). Rates are captures per second received by the client.

    python -m benchmarks capture [--captures 40] [--seconds 4]
"""
from __future__ import annotations

import argparse
import queue
import socket
import time

import numpy as np

from benchmarks.common import percentile_ms, print_table
from bus import topics
from bus.messages import CaptureRequest
from bus.node import BusTimeout, Node
from bus.stereo import subscribe_captures
from bus.session import BusConfig
from drivers.camera_service import CameraService, CameraServiceOptions
from drivers.joint_sample import JointSample
from drivers.trigger_board import SerialTriggerBoard, TriggerBoardConfig
from mocks.fake_cameras import FakeStereoCamera, PatternImageSource
from mocks.fake_trigger_board import FakeTriggerBoard

W, H = 1440, 1080


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _joint_state(stamp_ns: int) -> JointSample:
    return JointSample(stamp_ns, np.zeros(6), np.zeros(6), tuple(f"joint{i}" for i in range(1, 7)))


def main(argv: list[str]) -> None:
    ap = argparse.ArgumentParser(prog="python -m benchmarks capture", description=__doc__.split("\n")[0])
    ap.add_argument("--captures", type=int, default=40, help="sequential triggered captures")
    ap.add_argument("--seconds", type=float, default=4.0, help="duration of the continuous run")
    args = ap.parse_args(argv)

    cfg = BusConfig(robot="bench", hub=f"tcp/127.0.0.1:{_free_port()}")
    rows = []
    with FakeTriggerBoard() as fake:
        board = SerialTriggerBoard(TriggerBoardConfig(port=fake.port, open_settle_s=0.0, value_delay_s=0.01))
        cam = FakeStereoCamera(fake, PatternImageSource(W, H), _joint_state)
        drivers = Node("drivers", cfg, role="hub").open()   # the hub listens before the client joins
        client = Node("client", cfg)
        svc = CameraService(board, cam, drivers, _joint_state, options=CameraServiceOptions(capture_timeout_s=1.0))
        received: queue.Queue = queue.Queue()
        try:
            # a capture is received when its pairing and both images have arrived (bus/stereo.py)
            subscribe_captures(client, lambda msg: received.put((time.time_ns(), msg)))
            svc.start()
            deadline = time.monotonic() + 20
            while True:
                try:
                    client.request(topics.CAMERA_CAPTURE, CaptureRequest(request_id="warmup"), timeout_s=1.0)
                    break
                except BusTimeout:
                    if time.monotonic() > deadline:
                        raise SystemExit("camera service never answered")
            time.sleep(0.3)

            def drain() -> list:
                out = []
                while True:
                    try:
                        out.append(received.get_nowait())
                    except queue.Empty:
                        return out

            # --- triggered: sequential requests
            drain()
            svc._latency_ns.clear()
            ok = 0
            t0 = time.perf_counter()
            for i in range(args.captures):
                r = client.request(topics.CAMERA_CAPTURE, CaptureRequest(request_id=f"b{i}"), timeout_s=5.0)
                ok += r.ok
            deadline = time.monotonic() + 2.0
            got = drain()
            while len(got) < ok and time.monotonic() < deadline:
                time.sleep(0.01)
                got += drain()
            dt = time.perf_counter() - t0
            lat_rx = [(t - msg.trigger_stamp_ns) / 1e9 for t, msg in got]
            lat_pub = svc.latencies_ms() / 1e3
            rows.append(["triggered (sequential requests)", len(got), len(got) / dt,
                         percentile_ms(lat_pub, 50), percentile_ms(lat_pub, 99),
                         percentile_ms(lat_rx, 50), percentile_ms(lat_rx, 99),
                         int(svc.counts["capture_failed"])])

            # --- continuous at the board's maximum rate
            board.set_rate_hz(20)
            svc._latency_ns.clear()
            drain()
            svc.set_mode("continuous")
            t0 = time.perf_counter()
            time.sleep(args.seconds)
            svc.set_mode("triggered")
            dt = time.perf_counter() - t0
            time.sleep(0.3)
            got = drain()
            lat_rx = [(t - msg.trigger_stamp_ns) / 1e9 for t, msg in got]
            lat_pub = svc.latencies_ms() / 1e3
            st = cam.stats()
            rows.append(["continuous @ 20 Hz", len(got), len(got) / dt,
                         percentile_ms(lat_pub, 50), percentile_ms(lat_pub, 99),
                         percentile_ms(lat_rx, 50), percentile_ms(lat_rx, 99),
                         st.left.dropped + st.right.dropped + cam.fake_counts["busy_skips"]])
        finally:
            svc.stop()
            client.close()
            drivers.close()
            board.disconnect()
            cam.disconnect()

    print_table(f"capture: fake board (pty) + fake cameras {W}x{H} RGB -> CameraService -> Zenoh loopback -> client",
                ["mode", "captures", "captures/s", "trig->pub p50 ms", "trig->pub p99 ms",
                 "trig->client p50 ms", "trig->client p99 ms", "drops/failures"],
                rows, packages=["eclipse-zenoh", "protobuf", "pyserial"])


if __name__ == "__main__":
    import sys

    main(sys.argv[1:])
