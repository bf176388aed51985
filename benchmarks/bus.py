"""Bus throughput and latency between two processes on loopback: 4.7 MB frames and 1 KB messages.

Rows: our Node layer (protobuf RawImage / JointState with type attachments, reader threads) beside bare
Zenoh puts of the same bytes (the peer), as a ratio. Latency is the round trip through an echo process
(p50/p99) halved; throughput counts what the other process received in a timed burst.

    python -m benchmarks bus [--frames 200] [--small 20000]
"""
from __future__ import annotations

import argparse
import queue
import socket
import time

import numpy as np

from benchmarks.common import print_table
from bus import topics
from bus.messages import JointState, RawImage
from bus.node import Node, spawn_process
from bus.session import BusConfig

W, H = 1440, 1088  # the YOLO letterbox size, 4.7 MB in rgb8


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class EchoNode(Node):
    """Echoes `bench/ping/*` to `bench/pong/*` and counts `bench/burst/*`, reporting counts on request."""

    def setup(self) -> None:
        self.pong = {}
        self.counts: dict[str, int] = {}

        def on_ping(key: str, payload: bytes, type_name: str, _t: int) -> None:
            kind = key.rsplit("/", 1)[-1]
            if kind not in self.pong:
                self.pong[kind] = self.raw_publisher(f"bench/pong/{kind}", type_name)
            self.pong[kind].put_bytes(payload, type_name)

        def on_burst(key: str, payload: bytes, type_name: str, _t: int) -> None:
            if type_name:  # decode like a real subscriber would
                from bus import codec
                codec.decode(type_name, payload)
            self.counts[key] = self.counts.get(key, 0) + 1

        self.subscribe_raw("bench/ping/*", on_ping)
        self.subscribe_raw("bench/burst/*", on_burst, capacity=1 << 16)

        from bus.messages import ArmGoalResult

        def report(req):
            return ArmGoalResult(goal_id=req.goal_id, message=repr(self.counts))

        self.serve(topics.ARM_STOP, report)


def make_echo(hub: str) -> EchoNode:
    return EchoNode("bench-echo", BusConfig(robot="bench", hub=hub), role="hub")


def _wait_ready(node: Node) -> None:
    from bus.messages import ArmGoal
    from bus.node import BusTimeout
    deadline = time.time() + 30
    while True:
        try:
            node.request(topics.ARM_STOP, ArmGoal(goal_id="ready"), timeout_s=1.0)
            return
        except BusTimeout:
            if time.time() > deadline:
                raise


def _counts(node: Node) -> dict:
    from bus.messages import ArmGoal
    return eval(node.request(topics.ARM_STOP, ArmGoal(goal_id="c"), timeout_s=5).message)  # noqa: S307 - own repr


def run_case(node: Node, kind: str, payload: bytes, type_name: str, n_rtt: int, n_burst: int,
             bare: bool) -> tuple[float, float, float, int]:
    """(one-way p50 ms, one-way p99 ms, received msgs/s, received count) for one payload kind."""
    pongs: queue.Queue = queue.Queue()
    node.subscribe_raw(f"bench/pong/{kind}", lambda k, p, t, r: pongs.put(time.perf_counter()))
    time.sleep(0.3)
    if bare:  # the peer: zenoh session.put of the same bytes, no publisher object, no attachment
        session = node.session

        def send(key: str) -> None:
            session.put(key, payload)
    else:
        pubs = {}

        def send(key: str) -> None:
            if key not in pubs:
                pubs[key] = node.raw_publisher(key, type_name)
            pubs[key].put_bytes(payload, type_name)
    rtt = []
    for i in range(n_rtt + 5):
        t0 = time.perf_counter()
        send(f"bench/ping/{kind}")
        t1 = pongs.get(timeout=10)
        if i >= 5:
            rtt.append(t1 - t0)
    burst_key = f"bench/burst/{kind}-{'bare' if bare else 'node'}"
    t0 = time.perf_counter()
    for _ in range(n_burst):
        send(burst_key)
    # wait until the echo process has received them all (or stalls)
    got, last, last_change = 0, -1, time.time()
    while time.time() - last_change < 3.0:
        got = _counts(node).get(burst_key, 0)
        if got >= n_burst:
            break
        if got != last:
            last, last_change = got, time.time()
        time.sleep(0.01)
    elapsed = time.perf_counter() - t0
    half = np.asarray(rtt) * 1e3 / 2
    return float(np.percentile(half, 50)), float(np.percentile(half, 99)), got / elapsed, got


def main(argv: list[str]) -> None:
    ap = argparse.ArgumentParser(prog="python -m benchmarks bus", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=200, help="4.7 MB frames per burst")
    ap.add_argument("--small", type=int, default=20000, help="1 KB messages per burst")
    ap.add_argument("--rtt", type=int, default=200, help="round trips per case")
    a = ap.parse_args(argv)
    hub = f"tcp/127.0.0.1:{_free_port()}"
    proc = spawn_process("benchmarks.bus:make_echo", hub)
    node = Node("bench", BusConfig(robot="bench", hub=hub))
    rows = []
    try:
        _wait_ready(node)
        frame = np.random.default_rng(0).integers(0, 255, (H, W, 3), dtype=np.uint8)
        image = RawImage(width=W, height=H, encoding="rgb8", step=W * 3, data=frame.tobytes()).SerializeToString()
        js = JointState(stamp_ns=1, names=[f"joint{i}" for i in range(1, 7)], position=[0.1] * 6,
                        velocity=[0.0] * 6, effort=[0.0] * 6, seq=1).SerializeToString()
        small = js + bytes(1024 - len(js)) if len(js) < 1024 else js
        for label, kind, payload, tname, n in (
                ("4.7 MB RawImage", "frame", image, "foxglove.RawImage", a.frames),
                ("1 KB message", "small", small, "", a.small)):
            node_r = run_case(node, kind + "n", payload, tname, a.rtt, n, bare=False)
            bare_r = run_case(node, kind + "b", payload, tname, a.rtt, n, bare=True)
            rows.append([label, "blightscout Node", f"{node_r[3]}/{n}", f"{node_r[2]:.0f}", f"{node_r[0]:.3f}",
                         f"{node_r[1]:.3f}", f"{node_r[2] / bare_r[2]:.2f}"])
            rows.append([label, "bare session.put (peer)", f"{bare_r[3]}/{n}", f"{bare_r[2]:.0f}",
                         f"{bare_r[0]:.3f}", f"{bare_r[1]:.3f}", "1.00"])
    finally:
        node.close()
        proc.terminate()
        proc.join(10)
    print_table("bus: two processes on loopback (shared-memory transport on)",
                ["payload", "sender", "delivered", "msgs/s", "one-way p50 ms", "one-way p99 ms", "throughput ratio vs peer"],
                rows, packages=["eclipse-zenoh", "protobuf"])
