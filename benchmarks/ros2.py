"""The live ROS 2 face (`--ros2`) against our own bus, in one run: the same stream, two faces, one ratio.

A sender process (the run's: our bus hub, its publishers, and the ROS 2 bridge bus/ros2/bridge.py, as
`inspect --ros2` runs it) publishes each message once on our bus, images encoded as the camera service encodes
them (drivers/capture_encoding.py, put_bytes). Two receiver processes take it at the same
time, one from each face, each in its own process as the applications on either side would be (our viewer,
RViz): a bus node from our bus directly (protobuf), and a ROS 2 node over rmw_zenoh (bus.ros2) through the
bridge (CDR, rmw_zenoh attachment). Both readers keep every message they are given (our bus: a FIFO reader,
not the newest-wins one our image consumers use, which drops frames whenever its thread is descheduled; ROS 2:
bus.ros2's callback subscription), so the rows compare the transports, not reader policies. Senders are what
a run has: camera images may be dropped under congestion (our publisher, and the bridge's newest-wins read of
our bus), joint states are reliable.

Per stream and face: messages delivered of those sent, delivered msgs/s (first send to last delivery; the
median of the repetitions), latency (receive time minus the message's own stamp, set when it was sent: one
clock, one host) p50/p99, and throughput ratios, each the median of per-repetition ratios. Each repetition
runs the streams three ways, each within a minute of the others on a machine whose load drifts:
  - our bus alone: no bridge, the sender feeds one consumer, our bus's reader;
  - ROS 2 alone: a new bridge on, our bus's reader process's session closed, so the sender feeds one
    consumer again, the bridge, and through it the ROS 2 reader (`inspect --ros2` with nobody of ours
    watching). "ROS 2 alone / our bus alone" is the apples-to-apples ratio: each face with one reader;
  - both faces: our reader back beside the bridge. "ROS 2 / our bus, bridge on" is what a ROS 2 subscriber
    gets beside one of ours; "ROS 2 (beside) / our bus alone" mostly measures a second consumer of the
    sender on the same 2 cores (a second plain subscriber of our own costs about as much), not the transport.
Even repetitions run our bus alone first, odd ones last, so drift does not favour one face. Streams: 1440x1080
rgb8 images back to back (the most either face can carry), images at a camera rate, joint states at the arm's
stream rate (100 Hz: loss is counted by sequence number), and joint states back to back.

Shared memory (`--modes`, MODES): each mode is a sender, bridge and receivers of its own (`off`: none;
`implicit`: sessions take shared memory, payloads put as bytes; `shm`: payloads from bus/shm.py's buffers, as
blightscout runs), and every repetition runs all of them in turn, so modes are compared side by side too; the
summary gives each mode's goal line and ROS 2 in one mode against our bus alone in another. A mode named
`<mode>/subscribed` (e.g. `shm/subscribed`) is the same with the bridge in the sender's process reading the
images back from our bus (Ros2Bridge(direct=False): what it did before the direct face, and what a bridge in a
process of its own does) instead of tapping the image publisher (bus/taps.py, the default).

`--put-unmatched`: the ROS 2 alone phase runs each image stream twice in a row, in alternating order, on the same
sender, bridge and reader: as blightscout runs (our image publisher hands each frame to the tap and does not
put it while no subscriber of ours matches: bus.node.Publisher.unmatched), and with it putting every frame
anyway (what it did before), a row of its own ("ROS 2 alone, unmatched frames put"), so that change is measured
side by side within each repetition.

Where the time goes: every row also gives CPU milliseconds per message of the sending thread (with the direct
face the ROS publish runs on it too), of the whole sender process (its Zenoh threads, the bridge's) and of the
receiving process; on cores this busy every face is CPU-bound, so the faces' rates follow their CPU per frame.
`--cases` runs only some of the streams (e.g. `--cases images` for more repetitions of the back-to-back images).

    python -m benchmarks ros2 [--frames 120] [--seconds 5] [--image-hz 10] [--joint-hz 100] [--joints 5000]
                              [--reps 3] [--modes off,implicit,shm,shm/subscribed] [--pool-mb 128]
                              [--bridge-process] [--cases images,paced,joints,joint-burst] [--put-unmatched]

Goal (issue 34): ROS 2 >= 0.9x our bus's image throughput; joint states at the stream rate with no loss.

Ctrl-C (SIGINT, to this process or to the terminal's whole process group) or SIGTERM stops the streams, then
the bridge, the receiver processes and the sender's sessions, within seconds (bounded joins, then SIGTERM and
SIGKILL by pid); one line on stderr, exit status 130 (143 for SIGTERM), no table. The receivers ignore SIGINT
(the sender stops them) and leave when the sender's pipe closes, so none outlives it.
"""
from __future__ import annotations

import argparse
import multiprocessing
import os
import signal
import socket
import sys
import time
from collections import defaultdict
from dataclasses import dataclass

import numpy as np

from benchmarks.common import print_table

W, H = 1440, 1080
DOMAIN = 77
ROBOT = "bench"
ROS_TOPICS = ["/joint_states", "/camera/left/image_raw"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _receiver(face: str, hub: str, ros_ep: str, conn, shared_memory: bool = True) -> None:  # noqa: C901
    """One face's receiving process ("bus" or "ros2", each its own process as its own application would be):
    records stream -> [(receive ns, stamp ns, seq)] until told to stop, or until the sender's end of the pipe
    closes (the sender gone: EOFError), so it never outlives the sender. It was started with SIGINT blocked
    (Bench._spawn): a terminal's Ctrl-C reaches the whole process group, and it is the sender that stops this
    process (its sessions closed in order, no traceback), so SIGINT is ignored here before it is unblocked."""
    import threading

    signal.signal(signal.SIGINT, signal.SIG_IGN)        # a SIGINT pending since the start is discarded
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})

    from bus import codec, topics
    from bus.node import Node
    from bus.ros2 import Ros2Config, Ros2Context
    from bus.session import BusConfig

    lock = threading.Lock()
    got: dict[str, list[tuple[int, int, int]]] = defaultdict(list)

    def note(key: str, stamp_ns: int, seq: int) -> None:
        now = time.time_ns()
        with lock:
            got[f"{face}/{key}"].append((now, stamp_ns, seq))

    def on_bus(key: str, payload: bytes, type_name: str, _recv: int) -> None:
        msg = codec.decode(type_name, payload)
        if type_name == "foxglove.RawImage":
            note("image", msg.timestamp.ToNanoseconds(), 0)
        else:
            note("joint", msg.stamp_ns, msg.seq)

    def stamp(h) -> int:
        return int(h.stamp.sec) * 1_000_000_000 + int(h.stamp.nanosec)

    def bus_node() -> Node:
        n = Node("bench-rx", BusConfig(robot=ROBOT, hub=hub, shared_memory=shared_memory), role="member").open()
        n.subscribe_raw(topics.CAMERA_LEFT_IMAGE.key(ROBOT), on_bus, newest_only=False)   # keeps every frame
        n.subscribe_raw(topics.ARM_JOINT_STATE.key(ROBOT), on_bus)
        return n

    node = ctx = None
    if face == "bus":
        node = bus_node()
    else:
        ctx = Ros2Context(Ros2Config(router="", listen=[ros_ep], router_check_attempts=-1, domain_id=DOMAIN,
                                     shared_memory=shared_memory))
        rn = ctx.node("bench_rx")
        rn.subscription("/camera/left/image_raw", "sensor_msgs/msg/Image",
                        lambda m, info: note("image", stamp(m.header), info.sequence_number))
        rn.subscription("/joint_states", "sensor_msgs/msg/JointState",
                        lambda m, info: note("joint", stamp(m.header), info.sequence_number))
    try:
        conn.send("ready")
        while True:
            try:
                cmd = conn.recv()
            except (EOFError, OSError):     # the sender is gone
                break
            if cmd == "stop":
                break
            if cmd in ("detach", "attach"):     # our bus's reader leaves (its session closed) / comes back
                if cmd == "detach" and node is not None:
                    node.close()
                    node = None
                elif cmd == "attach" and node is None and face == "bus":
                    node = bus_node()
                conn.send({})
                continue
            with lock:
                if cmd == "count":
                    out = {k: len(v) for k, v in got.items()}
                else:               # "take": the records, and this process's CPU seconds so far
                    out = {k: list(v) for k, v in got.items()}
                    out[f"cpu/{face}"] = time.process_time()
                    got.clear()
            conn.send(out)
    finally:
        if ctx is not None:
            ctx.close()
        if node is not None:
            node.close()


#: a mode's variants (`<mode>/<path>`): how the images reach the ROS 2 face
PATHS = {
    "": "",
    "subscribed": "the bridge reads the images back from our bus",
}
#: the streams (--cases)
CASES = ("images", "paced", "joints", "joint-burst")

#: how the sender, the bridge and both receivers use Zenoh shared memory, one mode per Bench
MODES = {
    "off": "no shared memory ([bus]/[ros2] shared_memory = false)",
    "implicit": "sessions take shared memory, payloads put as bytes (Zenoh's transport_optimization copies them "
                "into its 16 MiB pool per link: this project before bus/shm.py)",
    "shm": "large payloads put from a shared-memory buffer (bus/shm.py, the default)",
}


class Bench:
    """The sender's side: our bus hub with the publishers, the bridge, and the receiver processes, all with
    shared memory as `mode` (MODES) says."""

    def __init__(self, bridge_process: bool = False, mode: str = "shm", pool_mb: int = 128) -> None:
        mode, _, path = mode.partition("/")
        self.direct = path != "subscribed"
        from bus import topics
        from bus.node import Node
        from bus.ros2 import Ros2Config
        from bus.session import BusConfig

        self.hub = f"tcp/127.0.0.1:{_free_port()}"
        self.ros_ep = f"tcp/127.0.0.1:{_free_port()}"
        if mode == "implicit" and bridge_process:
            raise ValueError("mode 'implicit' needs the bridge in the sender's process (it clears its pool)")
        self.mode = mode
        shared = mode != "off"
        self.node = self.bridge = self.bridge_thread = self.bridge_proc = None
        self.bridge_process = bridge_process
        self.conns, self.procs = [], []
        try:
            bus = BusConfig(robot=ROBOT, hub=self.hub, shared_memory=shared, shared_memory_pool_mb=pool_mb)
            self.node = Node("bench-drivers", bus, role="hub").open()
            self.image_pub = self.node.publisher(topics.CAMERA_LEFT_IMAGE)
            self.joint_pub = self.node.publisher(topics.ARM_JOINT_STATE)
            if mode == "implicit":
                self.image_pub._shm = self.joint_pub._shm = None
            # the ROS receiver listens, each repetition's bridge connects to it
            self._bus, self._ros_cfg = bus, Ros2Config(router="", connect=[self.ros_ep], router_check_attempts=-1,
                                                       domain_id=DOMAIN, topics=ROS_TOPICS, shared_memory=shared,
                                                       shared_memory_pool_mb=pool_mb)
            for face in ("bus", "ros2"):
                self._spawn(face, shared)
            for conn in self.conns:
                if not conn.poll(60) or conn.recv() != "ready":
                    raise RuntimeError("a receiver process did not start")
        except BaseException:       # Ctrl-C while starting too: nothing of it is left behind
            self.close(timeout_s=INTERRUPTED_CLOSE_S)
            raise
        rng = np.random.default_rng(0)
        self.frame = rng.integers(0, 255, (H, W, 3), dtype=np.uint8)
        self.seq = 0
        self._reader_cpu: dict[str, float] = {}     # receiver face -> its CPU seconds at its last take
        self.reader_cpu_s: dict[str, float] = {}    # receiver face -> CPU seconds between its last two takes

    def _spawn(self, face: str, shared: bool) -> None:
        """One receiver process (spawned: never a fork of a process with Zenoh running), started with SIGINT
        blocked so that it ignores a terminal's Ctrl-C from its first instruction on (_receiver)."""
        mp = multiprocessing.get_context("spawn")
        conn, child = mp.Pipe()
        proc = mp.Process(target=_receiver, args=(face, self.hub, self.ros_ep, child, shared), daemon=True)
        old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})   # held pending here meanwhile
        try:
            proc.start()
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)
        child.close()               # the receiver's end lives in the receiver: its exit closes the pipe
        self.conns.append(conn)
        self.procs.append(proc)

    def start_bridge(self) -> None:
        """The ROS 2 face, as `--ros2` starts it beside the drivers (in their process), or (--bridge-process,
        not how blightscout runs it) in a process of its own; warm_up then waits for it end to end."""
        from bus.ros2.bridge import Ros2Bridge
        if self.bridge_process:
            from bus.node import spawn_process
            self.bridge_proc = spawn_process("bus.ros2.bridge:Ros2Bridge", self._bus, self._ros_cfg)
            return
        self.bridge = Ros2Bridge(self._bus, self._ros_cfg, direct=self.direct)
        self.bridge_thread = self.bridge.run_in_thread()
        if not self.bridge.ready.wait(30) or self.bridge.error:    # Ctrl-C here: close() halts it
            raise RuntimeError(f"the ROS 2 bridge did not start: {self.bridge.error}")
        if self.mode == "implicit":
            self.bridge.ctx.shm = None

    def stop_bridge(self, timeout_s: float = 20.0) -> dict:
        """Both of the bridge's sessions closed: our bus is alone again. Returns its error counts (a bridge
        process's: none known). Bounded: a bridge process still there after timeout_s is killed; a bridge
        thread not done within a second has its bus session closed under it (bus.ros2.bridge.halt)."""
        if self.bridge_proc is not None:
            proc, self.bridge_proc = self.bridge_proc, None
            _end(proc, timeout_s, terminate_first=True)   # SIGTERM: the node's stop event, a clean close
            return {}
        if self.bridge is None:
            return {}
        from bus.ros2.bridge import halt
        errors = {k: v for k, v in self.bridge.stats.items() if k.startswith("error:")}
        halt(self.bridge, self.bridge_thread, timeout_s)    # a bridge still starting (Ctrl-C) too
        self.bridge = self.bridge_thread = None
        return errors

    def send_image(self) -> None:
        from drivers.capture_encoding import raw_image_bytes, raw_image_parts
        self.image_pub.put_bytes(raw_image_bytes(raw_image_parts(self.frame, time.time_ns(),
                                                                 "camera_left_optical_frame")), "foxglove.RawImage")

    def send_joint(self) -> None:
        from bus.convert import joint_state_msg
        self.seq += 1
        self.joint_pub.put(joint_state_msg(np.full(6, 1e-3 * self.seq), time.time_ns(), seq=self.seq))

    def _ask(self, cmd: str, timeout_s: float = 30.0) -> dict:
        """Both receivers' answers to `cmd`; RuntimeError for one that does not answer within timeout_s."""
        out: dict = {}
        for conn in self.conns:
            conn.send(cmd)
        for conn in self.conns:
            out.update(self._answer(conn, cmd, timeout_s))
        return out

    @staticmethod
    def _answer(conn, cmd: str, timeout_s: float = 30.0):
        if not conn.poll(timeout_s):
            raise RuntimeError(f"a receiver process did not answer {cmd!r} within {timeout_s:.0f} s")
        return conn.recv()

    def bus_reader(self, on: bool) -> None:
        """Our bus's receiver process joins (its own session, subscribed) or leaves (session closed), so that
        the bridge can be the sender's only consumer, as it is beside a run nobody of ours watches."""
        cmd = "attach" if on else "detach"
        self.conns[0].send(cmd)
        self._answer(self.conns[0], cmd)

    def take(self, settle_s: float = 1.0, keys: tuple[str, ...] = ()) -> dict:
        """What the receiver got since the last take, once its counts of `keys` stopped growing for settle_s."""
        last, since = None, time.monotonic()
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            counts = self._ask("count")
            if counts != last:
                last, since = counts, time.monotonic()
            elif time.monotonic() - since >= settle_s and all(counts.get(k) for k in keys):
                break
            time.sleep(0.05)
        out = self._ask("take")
        self.reader_cpu_s = {}
        for k in [k for k in out if k.startswith("cpu/")]:
            face, cpu = k[4:], out.pop(k)
            if face in self._reader_cpu:
                self.reader_cpu_s[face] = cpu - self._reader_cpu[face]
            self._reader_cpu[face] = cpu
        return out

    def warm_up(self, faces: tuple[str, ...]) -> None:
        """Until `faces` deliver both streams (subscriptions matched end to end), then forget it."""
        deadline = time.monotonic() + 60
        keys = tuple(f"{f}/{k}" for f in faces for k in ("image", "joint"))
        while time.monotonic() < deadline:
            self.send_image()
            self.send_joint()
            counts = self._ask("count")
            if all(counts.get(k) for k in keys):
                break
            time.sleep(0.2)
        else:
            raise RuntimeError("the receiver never heard both faces")
        self.take(settle_s=0.5, keys=keys)

    def close(self, timeout_s: float = 20.0) -> None:
        """Everything of this Bench stopped, within about timeout_s + 3 s: the bridge first (what streams out),
        then the receivers (told to stop; SIGTERM, then SIGKILL, by pid, for one still there at the deadline),
        then the sender's session."""
        deadline = time.monotonic() + timeout_s
        left = lambda: max(0.0, deadline - time.monotonic())  # noqa: E731
        try:
            if self.bridge is not None or self.bridge_proc is not None:
                self.stop_bridge(timeout_s=left() / 2)
        finally:
            for conn in self.conns:
                try:
                    conn.send("stop")
                except OSError:         # that receiver is gone already
                    pass
            for proc in self.procs:
                _end(proc, left())
            for conn in self.conns:
                conn.close()
            self.conns, self.procs = [], []
            if self.node is not None:
                self.node.close()


#: how long an interrupted run gives each Bench to stop before its processes are terminated
INTERRUPTED_CLOSE_S = 3.0


def _end(proc: multiprocessing.process.BaseProcess, timeout_s: float, terminate_first: bool = False) -> None:
    """Wait up to timeout_s for `proc` to exit (after a SIGTERM with terminate_first), then SIGTERM it, then
    SIGKILL it: it is gone (and reaped) when this returns, within about timeout_s + 3 s."""
    if terminate_first and proc.is_alive():
        proc.terminate()
    proc.join(timeout_s)
    if proc.is_alive():
        proc.terminate()
        proc.join(2.0)
    if proc.is_alive():
        proc.kill()
        proc.join(1.0)


class _Stop:
    """SIGINT/SIGTERM while the benchmark runs: the first one raises KeyboardInterrupt in the main thread
    (while `armed`: the streams stop where they are); later ones, and any during the closing, are only
    noted, so that the bounded close is never cut short."""

    def __init__(self) -> None:
        self.signum: int | None = None
        self.armed = True

    def __call__(self, signum: int, frame: object = None) -> None:  # noqa: ARG002 - signal handler signature
        first = self.signum is None
        if first:
            self.signum = signum
        if first and self.armed:
            self.armed = False
            raise KeyboardInterrupt


def _burst(b: Bench, send, n: int) -> tuple[int, float]:
    t0 = time.time_ns()
    for _ in range(n):
        send()
    return t0, (time.time_ns() - t0) / 1e9


def _paced(b: Bench, send, hz: float, seconds: float) -> tuple[int, int]:
    n = int(round(hz * seconds))
    t0 = time.time_ns()
    start = time.perf_counter()
    for i in range(n):
        delay = start + i / hz - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
        send()
    return t0, n


@dataclass
class Leg:
    """One stream on one face in one repetition: what was delivered of what was sent, and how fast."""
    sent: int
    delivered: int
    rate: float                  # messages delivered per second, from the first send to the last delivery
    latency_ms: list[float]      # receive time minus the message's stamp, one clock
    missing: int | None = None   # sequence numbers not delivered (streams that carry them), None otherwise
    reordered: bool = False
    # CPU ms per message: the sending thread (with the direct face, the ROS publish on it too) and the whole
    # sender process (its Zenoh threads, the bridge) per message sent; the receiver process per message
    # delivered (None: not measured)
    sender_ms: float | None = None
    process_ms: float | None = None
    reader_ms: float | None = None


def leg(recs: list[tuple[int, int, int]], sent: int, t0_ns: int) -> Leg:
    """A Leg from a receiver's records (receive ns, stamp ns, sequence number or 0) of a stream started at t0_ns."""
    recs = sorted(recs)
    if not recs:
        return Leg(sent, 0, 0.0, [])
    rate = len(recs) / max((recs[-1][0] - t0_ns) / 1e9, 1e-9)
    seqs = [q for _, _, q in recs]
    missing, reordered = None, False
    if seqs[0]:
        ordered = sorted(seqs)
        missing = (ordered[-1] - ordered[0] + 1) - len(set(ordered))
        reordered = seqs != ordered
    return Leg(sent, len(recs), rate, [(r - st) / 1e6 for r, st, _ in recs], missing, reordered)


ALONE, BESIDE, ROS = "our bus, no bridge", "our bus, bridge on", "ROS 2 via bridge"
ROS_ALONE = "ROS 2 alone (bridge, no bus reader)"
ROS_ALONE_PUT = "ROS 2 alone, unmatched frames put"
FACES = (ALONE, ROS_ALONE, ROS_ALONE_PUT, BESIDE, ROS)


def ratio(legs: dict[str, list[Leg]], face: str, versus: str) -> float | None:
    """The median over repetitions of face's rate / versus's rate in the same repetition (None: no data)."""
    return cross_ratio(legs.get(face, []), legs.get(versus, []))


def cross_ratio(legs: list[Leg], versus: list[Leg]) -> float | None:
    """The median over repetitions of legs' rate / versus's rate in the same repetition (two modes)."""
    r = [a.rate / b.rate for a, b in zip(legs, versus) if b.rate > 0]
    return float(np.median(r)) if r else None


def table_rows(results: dict[str, dict[str, list[Leg]]]) -> list[list[str]]:
    """One row per stream and face: delivered of sent over all repetitions, the median rate, latency
    percentiles over all messages, the throughput ratios (medians of per-repetition ratios) against our bus in
    the same repetition with the bridge on and against our bus alone, sequence gaps, and CPU per message
    (medians over repetitions: the sending thread, the sender process, the receiver process)."""
    rows = []
    for stream, legs in results.items():
        for face in FACES:
            runs = legs.get(face, [])
            if not runs:
                continue
            lat = [x for r in runs for x in r.latency_ms]
            p50, p99 = (f"{np.percentile(lat, q):.2f}" for q in (50, 99)) if lat else ("-", "-")
            beside = ratio(legs, face, BESIDE) if face not in (ALONE, ROS_ALONE, ROS_ALONE_PUT) else None
            alone = ratio(legs, face, ALONE)
            seq = ""
            if any(r.missing is not None for r in runs):
                seq = f"{sum(r.missing or 0 for r in runs)} missing" + (", reordered" if any(r.reordered for r in runs)
                                                                       else "")
            cpu = []
            for attr in ("sender_ms", "process_ms", "reader_ms"):
                v = [getattr(r, attr) for r in runs if getattr(r, attr) is not None]
                cpu.append(f"{np.median(v):.3f}" if v else "-")
            rows.append([stream, face, f"{sum(r.delivered for r in runs)}/{sum(r.sent for r in runs)}",
                         f"{np.median([r.rate for r in runs]):.1f}", p50, p99,
                         "-" if beside is None else f"{beside:.2f}", "-" if alone is None else f"{alone:.2f}", seq,
                         *cpu])
    return rows


def main(argv: list[str]) -> None:
    ap = argparse.ArgumentParser(prog="python -m benchmarks ros2", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=120, help="images sent back to back")
    ap.add_argument("--seconds", type=float, default=5.0, help="length of each paced stream")
    ap.add_argument("--image-hz", type=float, default=10.0, help="the paced image stream's rate")
    ap.add_argument("--joint-hz", type=float, default=100.0, help="the joint-state stream rate (the arm's: 100)")
    ap.add_argument("--joints", type=int, default=5000, help="joint states sent back to back")
    ap.add_argument("--reps", type=int, default=3,
                    help="repetitions (each: our bus alone; a new bridge with ROS 2 alone, then both faces)")
    ap.add_argument("--bridge-process", action="store_true",
                    help="run the bridge in a process of its own (blightscout runs it as a thread of the drivers' "
                         "process: this shows what moving it would buy)")
    ap.add_argument("--pool-mb", type=int, default=128, help="[bus]/[ros2] shared_memory_pool_mb of the sender")
    ap.add_argument("--modes", default="off,implicit,shm",
                    help="shared-memory modes, comma-separated, each its own sender, bridge and receivers, "
                         "alternated within each repetition: " + "; ".join(f"{k}: {v}" for k, v in MODES.items())
                         + "; each may take a variant, <mode>/<variant>: "
                         + "; ".join(f"{k}: {v}" for k, v in PATHS.items() if k))
    ap.add_argument("--put-unmatched", action="store_true",
                    help="ROS 2 alone: each image stream also with our image publisher putting the frames no "
                         "subscriber of ours matches (as before it skipped them), side by side on the same sender")
    ap.add_argument("--cases", default=",".join(CASES),
                    help="the streams, comma-separated: images (1440x1080 back to back), paced (images at "
                         "--image-hz), joints (joint states at --joint-hz), joint-burst (joint states back to back)")
    a = ap.parse_args(argv)
    chosen = [c.strip() for c in a.cases.split(",") if c.strip()]
    if not chosen or set(chosen) - set(CASES):
        ap.error(f"--cases: unknown {', '.join(sorted(set(chosen) - set(CASES))) or '(none given)'}; "
                 f"known: {', '.join(CASES)}")
    modes = [m.strip() for m in a.modes.split(",") if m.strip()]
    unknown = [m for m in modes if m.partition("/")[0] not in MODES or m.partition("/")[2] not in PATHS]
    if unknown or not modes:
        ap.error(f"--modes: unknown {', '.join(unknown) or '(none given)'}; known: {', '.join(MODES)}")
    burst = f"{W}x{H} rgb8 image, back to back"
    all_cases = (
        (burst, "image", lambda b: _burst(b, b.send_image, a.frames)[0], a.frames),
        (f"{W}x{H} rgb8 image, {a.image_hz:g} Hz", "image",
         lambda b: _paced(b, b.send_image, a.image_hz, a.seconds)[0], int(round(a.image_hz * a.seconds))),
        (f"JointState, {a.joint_hz:g} Hz", "joint", lambda b: _paced(b, b.send_joint, a.joint_hz, a.seconds)[0],
         int(round(a.joint_hz * a.seconds))),
        ("JointState, back to back", "joint", lambda b: _burst(b, b.send_joint, a.joints)[0], a.joints),
    )
    cases = tuple(c for name, c in zip(CASES, all_cases) if name in chosen)

    def label_of(label: str, mode: str) -> str:
        return f"{label} [{mode}]" if len(modes) > 1 else label

    results: dict[str, dict[str, list[Leg]]] = defaultdict(lambda: defaultdict(list))
    for label, *_ in cases:                              # the table's order; a case not run stays empty
        for m in modes:
            results[label_of(label, m)] = defaultdict(list)
    loads, errors = [], {}
    benches: dict[str, Bench] = {}
    where_now = "while starting"
    stop = _Stop()
    handlers = {sig: signal.signal(sig, stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        def phase(b: Bench, m: str, faces: dict[str, str], rep: int = 0, put_too: str = "") -> None:
            """Every case once, each receiver face in `faces` (receiver -> result face) kept; with `put_too` (a
            face) each image case also once with our image publisher putting unmatched frames, kept as that
            face, before or after the other (alternating with `rep`)."""
            b.warm_up(tuple(faces))
            for label, kind, run, sent in cases:
                variants = [(False, faces)]
                if put_too and kind == "image":
                    variants.append((True, {f: put_too for f in faces}))
                    variants = variants[::-1] if rep % 2 else variants
                for put, as_faces in variants:
                    b.image_pub._skip_unmatched = not put
                    try:
                        thread0, process0 = time.thread_time(), time.process_time()
                        t0 = run(b)
                        thread_s = time.thread_time() - thread0
                        got = b.take(keys=tuple(f"{f}/{kind}" for f in faces))
                        process_s = time.process_time() - process0
                    finally:
                        b.image_pub._skip_unmatched = True
                    for f, face in as_faces.items():
                        g = leg(got.get(f"{f}/{kind}", []), sent, t0)
                        g.sender_ms, g.process_ms = 1e3 * thread_s / sent, 1e3 * process_s / sent
                        if g.delivered and f in b.reader_cpu_s:
                            g.reader_ms = 1e3 * b.reader_cpu_s[f] / g.delivered
                        results[label_of(label, m)][face].append(g)

        def bus_alone(b: Bench, m: str, rep: int) -> None:    # our bus alone: sender -> one bus reader, no bridge
            phase(b, m, {"bus": ALONE})

        def with_bridge(b: Bench, m: str, rep: int) -> None:
            b.start_bridge()
            b.bus_reader(False)                          # ROS 2 alone: sender + bridge -> one ROS 2 reader
            phase(b, m, {"ros2": ROS_ALONE}, rep, ROS_ALONE_PUT if a.put_unmatched else "")
            b.bus_reader(True)                           # both faces at once: the face beside our bus
            phase(b, m, {"bus": BESIDE, "ros2": ROS})
            for k, v in b.stop_bridge().items():
                errors[k] = errors.get(k, 0) + v

        try:
            for m in modes:
                where_now = f"while starting its [{m}] processes"
                benches[m] = Bench(bridge_process=a.bridge_process, mode=m, pool_mb=a.pool_mb)
            for rep in range(a.reps):
                for m, b in benches.items():             # the modes alternate: each repetition runs all of them
                    loads.append(os.getloadavg()[0])
                    where_now = f"in repetition {rep + 1} of {a.reps} [{m}]"
                    print(f"ros2: repetition {rep + 1} of {a.reps} [{m}]", flush=True)
                    # the order alternates too, so drifting load does not favour one face
                    for step in ((bus_alone, with_bridge) if rep % 2 == 0 else (with_bridge, bus_alone)):
                        step(b, m, rep)
        finally:
            stop.armed = False                           # a signal from here on waits for the bounded close
            close_s = INTERRUPTED_CLOSE_S if stop.signum is not None else 20.0
            for b in benches.values():
                b.close(timeout_s=close_s)
    except KeyboardInterrupt:
        if stop.signum is None:                          # not ours (Python's own handler was not replaced)
            stop.signum = signal.SIGINT
    finally:
        for sig, h in handlers.items():
            signal.signal(sig, h)
    if stop.signum is not None:
        from blightscout.stop import exit_code_for, reason_for
        print(f"benchmarks ros2: {reason_for(stop.signum)} {where_now}: the streams, the bridge and the "
              f"receiver processes stopped, no table printed", file=sys.stderr, flush=True)
        raise SystemExit(exit_code_for(stop.signum))
    loads.append(os.getloadavg()[0])
    where = "in a process of its own" if a.bridge_process else "a thread of the sender's process"
    print_table(f"ros2: the same stream on our bus and on ROS 2 (rmw_zenoh, through the bridge: {where}), two "
                f"receiver processes on loopback, {a.reps} repetitions, shared memory [{', '.join(modes)}] "
                f"alternated; load average {min(loads):.1f}-{max(loads):.1f}",
                ["stream", "face", "delivered", "msgs/s (median)", "latency p50 ms", "latency p99 ms",
                 "ratio vs our bus, bridge on", "ratio vs our bus alone", "sequence",
                 "sender thread CPU ms/msg", "sender process CPU ms/msg", "receiver CPU ms/msg"],
                table_rows(results), packages=["eclipse-zenoh", "protobuf", "rosbags"])
    for m in modes:
        base, _, path = m.partition("/")
        print(f"  [{m}] {MODES[base]}" + (f"; {PATHS[path]}" if path else
                                          "" if a.bridge_process else "; images tapped at the publisher (direct)"))
    print("frames our image publisher handed to the ROS 2 face's tap without putting them (no subscriber of ours): "
          + ", ".join(f"[{m}] {b.image_pub.unmatched}" for m, b in benches.items()))
    from bus import shm
    p = shm.pool(a.pool_mb)
    why = f"; unavailable: {p.unavailable}" if p.unavailable else ""
    print(f"the sender's shared-memory pool ({a.pool_mb} MiB, its publishers' and the bridge's): {p.sent} payloads "
          f"from it, {p.fallbacks} over the socket while it was full{why}")
    cpu = lambda r: "-" if r.process_ms is None or r.reader_ms is None else f"{r.process_ms + r.reader_ms:.2f}"  # noqa: E731
    for m in modes if "images" in chosen else ():
        legs = results[label_of(burst, m)]
        per_rep = {f: " ".join(f"{r.rate:.1f}" for r in legs[f]) for f in FACES if legs[f]}
        print(f"back-to-back images per repetition [{m}] (msgs/s): "
              + "; ".join(f"{f}: {v}" for f, v in per_rep.items()))
        print(f"  CPU ms per frame, sender process + receiver, per repetition [{m}]: "
              + "; ".join(f"{f}: {' '.join(cpu(r) for r in legs[f])}" for f in (ALONE, ROS_ALONE, ROS_ALONE_PUT)
                          if legs[f]))
    if len(modes) > 1 and "images" in chosen:
        for m in modes:
            for base in modes:
                if base != m:
                    r = cross_ratio(results[label_of(burst, m)][ROS_ALONE],
                                    results[label_of(burst, base)][ALONE])
                    print(f"back-to-back images: ROS 2 alone [{m}] / our bus alone [{base}], same repetitions: "
                          f"{'-' if r is None else f'{r:.2f}'}x")
    met = lambda r: "met" if (r or 0) >= 0.9 else "NOT met"  # noqa: E731
    for m in modes:
        legs = results[label_of(burst, m)]
        each = ratio(legs, ROS_ALONE, ALONE)
        beside, alone = ratio(legs, ROS, BESIDE), ratio(legs, ROS, ALONE)
        joints = results[label_of(f"JointState, {a.joint_hz:g} Hz", m)]
        lossless = all(r.delivered == r.sent and not r.missing for r in joints[ROS] + joints[ROS_ALONE])
        before = ratio(legs, ROS_ALONE_PUT, ALONE)
        was = f" (unmatched frames put, as before: {before:.2f}x)" if before is not None else ""
        images = (f"each face alone (one reader each) {each or 0:.2f}x ({met(each)}){was}; ROS 2 beside our bus's "
                  f"reader {beside or 0:.2f}x ({met(beside)}); ROS 2 beside our reader / our bus alone (the cost "
                  f"of a second consumer, not of the transport) {alone or 0:.2f}x" if "images" in chosen
                  else "not run (--cases)")
        js = ("met" if lossless else "NOT met") if "joints" in chosen else "not run (--cases)"
        print(f"goal (issue 34) [{m}]: ROS 2 images >= 0.9x our bus: {images}; joint states at {a.joint_hz:g} Hz "
              f"with no loss: {js}")
    if errors:
        print(f"bridge errors: {errors}")
