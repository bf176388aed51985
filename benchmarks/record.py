"""Sustained recording through the bus: two 1440x1080 RGB streams at 10 Hz + joint states at 100 Hz.

`python -m benchmarks record [--duration-s 8] [--out-dir /tmp] [--skip-bus] [--skip-writers]`

Table 1 (through the bus): a spawned publisher process sends CAMERA_LEFT_IMAGE/CAMERA_RIGHT_IMAGE (foxglove
RawImage, 4.67 MB each, newest-only/DROP as live) and ARM_JOINT_STATE; the recorder node (this process) writes
them. Per configuration: camera frames sent / received by the recorder / written, frames/s written, frames
lost on the bus (sent - received: newest-only publishers drop under congestion), recorder drops (received but
not written: its queue was full), joint states lost (sent - written), CPU of the recorder process (cores, from
process CPU time over the publishing window), disk MB/s. Goal: zero drops at 10 Hz raw.

Table 2 (writers alone, no bus): ms per frame pair + 10 joint states written by the `mcap` package's own
Writer, foxglove-sdk's Channel writer, and McapRecordWriter (both backends), on the same message bytes.
"""
from __future__ import annotations

import argparse
import multiprocessing
import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks.common import print_table

W, H = 1440, 1080
PACKAGES = ["eclipse-zenoh", "mcap", "foxglove-sdk", "opencv-python-headless", "protobuf"]


def _frames(n: int = 4, seed: int = 0) -> list[np.ndarray]:
    """Photo-like smooth images plus sensor noise (sigma 3): what chunk compression faces on real frames."""
    import cv2
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        coarse = rng.integers(0, 256, (H // 24, W // 24, 3), dtype=np.uint8)
        img = cv2.resize(coarse, (W, H), interpolation=cv2.INTER_CUBIC).astype(np.int16)
        img += rng.normal(0, 3, img.shape).astype(np.int16)
        out.append(np.clip(img, 0, 255).astype(np.uint8))
    return out


def _publisher_main(hub: str, robot: str, duration_s: float, start_delay_s: float, result_q) -> None:
    """Spawned process: publish the two image streams at 10 Hz and joint states at 100 Hz for duration_s."""
    from bus import topics
    from bus.messages import JointState, RawImage
    from bus.node import Node
    from bus.session import BusConfig

    frames = [f.tobytes() for f in _frames()]
    node = Node("bench_drivers", BusConfig(robot=robot, hub=hub))
    sent = {"left": 0, "right": 0, "joint": 0}
    try:
        left, right = node.publisher(topics.CAMERA_LEFT_IMAGE), node.publisher(topics.CAMERA_RIGHT_IMAGE)
        js = node.publisher(topics.ARM_JOINT_STATE)
        time.sleep(start_delay_s)
        result_q.put("start")
        t0 = time.monotonic()
        i = 0
        while True:
            t_next = t0 + i * 0.01
            now = time.monotonic()
            if now - t0 >= duration_s:
                break
            if t_next > now:
                time.sleep(t_next - now)
            js.put(JointState(stamp_ns=time.time_ns(), seq=i, position=[0.001 * i] * 6))
            sent["joint"] += 1
            if i % 10 == 0:
                for side, pub in (("left", left), ("right", right)):
                    img = RawImage(width=W, height=H, encoding="rgb8", step=W * 3, frame_id=side,
                                   data=frames[(i // 10) % len(frames)])
                    img.timestamp.FromNanoseconds(time.time_ns())
                    pub.put(img)
                    sent[side] += 1
            i += 1
        time.sleep(0.3)   # let the last samples leave before the session closes
    finally:
        node.close()
        result_q.put(sent)


def _bus_run(out_dir: Path, backend: str, compression: str, jpeg: int, duration_s: float) -> list:
    import socket

    from bus import topics
    from bus.session import BusConfig
    from recorder.config import RecorderConfig
    from recorder.recorder_node import RecorderNode

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    bus = BusConfig(robot="bench", hub=f"tcp/127.0.0.1:{port}")
    path = out_dir / f"bench_{backend}_{compression}_{jpeg}.mcap"
    rec = RecorderNode(path, bus, RecorderConfig(backend=backend, compression=compression, jpeg_quality=jpeg,
                                                 min_free_disk_mb=500), role="hub")
    th = rec.run_in_thread()
    rec.ready.wait(10)
    ctx = multiprocessing.get_context("spawn")
    q = ctx.Queue()
    proc = ctx.Process(target=_publisher_main, args=(bus.hub, bus.robot, duration_s, 2.0, q))
    proc.start()
    # measure only the publishing window (the publisher waits 2 s for its subscriptions to route)
    assert q.get(timeout=120) == "start"
    cpu0, t0 = time.process_time(), time.monotonic()
    sent = q.get(timeout=duration_s + 60)
    time.sleep(0.5)                       # let the last frames arrive and be written
    cpu1, t1 = time.process_time(), time.monotonic()
    proc.join(timeout=20)
    rec.stop()
    th.join(timeout=60)
    c = rec.status_counters()
    lk, rk, jk = (topics.CAMERA_LEFT_IMAGE.key("bench"), topics.CAMERA_RIGHT_IMAGE.key("bench"),
                  topics.ARM_JOINT_STATE.key("bench"))
    written_img = int(c.get(f"{lk}.written", 0) + c.get(f"{rk}.written", 0))
    received_img = int(c.get(f"{lk}.received", 0) + c.get(f"{rk}.received", 0))
    sent_img = sent["left"] + sent["right"]
    size_mb = sum(p.stat().st_size for p in rec.writer.paths) / 1e6
    for p in rec.writer.paths:
        p.unlink()
    label = f"{backend} {'jpeg q%d' % jpeg if jpeg else compression}"
    return [label, sent_img, received_img, written_img, written_img / duration_s, sent_img - received_img,
            int(c.get("dropped_total", 0)), sent["joint"] - int(c.get(f"{jk}.written", 0)),
            (cpu1 - cpu0) / (t1 - t0), size_mb / duration_s]


def _writer_rows(out_dir: Path, n_pairs: int = 20) -> list:
    """Writers alone on the same bytes: ms per (2 frames + 10 joint states)."""
    import foxglove
    from foxglove.mcap import MCAPCompression, MCAPWriteOptions
    from mcap.writer import CompressionType, Writer

    from bus import codec
    from bus.messages import JointState, RawImage
    from recorder.mcap_writer import McapRecordWriter, McapWriterOptions

    img_name, js_name = "foxglove.RawImage", "blightscout.JointState"
    img_schema, js_schema = codec.schema_for(img_name), codec.schema_for(js_name)
    imgs = [RawImage(width=W, height=H, encoding="rgb8", step=W * 3, data=f.tobytes()).SerializeToString()
            for f in _frames()]
    js = [JointState(seq=i, position=[0.1] * 6).SerializeToString() for i in range(10)]
    rows = []

    def run(label: str, write, finish) -> None:
        t0 = time.perf_counter()
        for i in range(n_pairs):
            write("/left", img_name, img_schema, imgs[i % len(imgs)], i * 100_000_000)
            write("/right", img_name, img_schema, imgs[(i + 1) % len(imgs)], i * 100_000_000)
            for k in range(10):
                write("/js", js_name, js_schema, js[k], i * 100_000_000 + k * 10_000_000)
        finish()
        dt = (time.perf_counter() - t0) / n_pairs
        rows.append([label, dt * 1e3, 1.0 / dt * 2])

    for comp in ("none", "zstd"):
        # the mcap package's own writer
        f = open(out_dir / "w_mcap.mcap", "wb")
        w = Writer(f, compression={"none": CompressionType.NONE, "zstd": CompressionType.ZSTD}[comp])
        w.start()
        ids: dict = {}

        def mcap_write(topic, name, schema, data, t, w=w, ids=ids):
            if topic not in ids:
                ids[topic] = w.register_channel(topic, "protobuf", w.register_schema(name, "protobuf", schema))
            w.add_message(ids[topic], log_time=t, publish_time=t, data=data)

        run(f"mcap.Writer {comp}", mcap_write, lambda w=w, f=f: (w.finish(), f.close()))
        # foxglove-sdk's writer
        ctx = foxglove.Context()
        fw = foxglove.open_mcap(str(out_dir / "w_fg.mcap"), allow_overwrite=True, context=ctx,
                                writer_options=MCAPWriteOptions(
                                    compression=None if comp == "none" else MCAPCompression.Zstd))
        chans: dict = {}

        def fg_write(topic, name, schema, data, t, ctx=ctx, chans=chans):
            if topic not in chans:
                chans[topic] = foxglove.Channel(topic, message_encoding="protobuf", context=ctx,
                                                schema=foxglove.Schema(name=name, encoding="protobuf", data=schema))
            chans[topic].log(data, log_time=t)

        run(f"foxglove-sdk Channel {comp}", fg_write, fw.close)
        for backend in ("mcap", "foxglove"):
            rw = McapRecordWriter(out_dir / "w_rec.mcap", McapWriterOptions(backend=backend, compression=comp,
                                                                           min_free_disk_mb=100))
            run(f"McapRecordWriter[{backend}] {comp}",
                lambda topic, name, schema, data, t, rw=rw: rw.write(topic, name, "protobuf", schema, data, t),
                rw.close)
    rw = McapRecordWriter(out_dir / "w_rec.mcap", McapWriterOptions(compression="none", jpeg_quality=90,
                                                                   min_free_disk_mb=100))
    run("McapRecordWriter[foxglove] jpeg q90",
        lambda topic, name, schema, data, t: rw.write(topic, name, "protobuf", schema, data, t), rw.close)
    for p in ("w_mcap.mcap", "w_fg.mcap", "w_rec.mcap"):
        (out_dir / p).unlink(missing_ok=True)
    return rows


def main(argv: list[str]) -> None:
    ap = argparse.ArgumentParser(prog="python -m benchmarks record", description=__doc__.split("\n")[0])
    ap.add_argument("--duration-s", type=float, default=8.0, help="publishing time per configuration")
    ap.add_argument("--out-dir", default=None, help="where the (deleted) recordings go (default: a temp dir)")
    ap.add_argument("--skip-bus", action="store_true")
    ap.add_argument("--skip-writers", action="store_true")
    a = ap.parse_args(argv)
    out_dir = Path(a.out_dir or tempfile.mkdtemp(prefix="bench_record_"))
    out_dir.mkdir(parents=True, exist_ok=True)
    free_gb = shutil.disk_usage(out_dir).free / 1e9
    need_gb = 0.1 * a.duration_s * 6
    if free_gb < need_gb + 1:
        raise SystemExit(f"need about {need_gb:.1f} GB free in {out_dir}, have {free_gb:.1f} GB")
    try:
        if not a.skip_bus:
            rows = []
            for backend, comp, jpeg in [("foxglove", "none", 0), ("foxglove", "zstd", 0), ("foxglove", "none", 90),
                                        ("mcap", "none", 0), ("mcap", "zstd", 0), ("mcap", "none", 90)]:
                rows.append(_bus_run(out_dir, backend, comp, jpeg, a.duration_s))
            print_table(f"record through the bus: 2 x {W}x{H} RGB @ 10 Hz + joints @ 100 Hz, {a.duration_s:g} s, "
                        f"{os.cpu_count()} cores",
                        ["writer", "frames sent", "received", "written", "frames/s", "lost on bus",
                         "recorder drops", "joints lost", "CPU cores", "disk MB/s"], rows, packages=PACKAGES)
        if not a.skip_writers:
            print_table("writers alone, same bytes (2 RawImage 4.67 MB + 10 JointState per step)",
                        ["writer", "ms/step", "frames/s"], _writer_rows(out_dir), packages=PACKAGES)
    finally:
        if a.out_dir is None:
            shutil.rmtree(out_dir, ignore_errors=True)
