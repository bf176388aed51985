"""Sustained recording through the bus: two 1440x1080 RGB streams at 10 Hz + joint states at 100 Hz.

`python -m benchmarks record [--duration-s 8] [--out-dir /tmp] [--skip-bus] [--skip-writers] [--layouts split inline]
[--configs N]`

Table 1 (through the bus): a spawned publisher process sends captures exactly as the camera service encodes
them (layout "split": CAMERA_LEFT_IMAGE + CAMERA_RIGHT_IMAGE foxglove RawImage, 4.67 MB each, newest-only/DROP
as live, then the pixel-less CAMERA_STEREO pairing; layout "inline": one StereoCapture holding both images, as
before the per-camera channels) and ARM_JOINT_STATE; the recorder node (this process) writes them. Per
configuration: captures sent, complete captures in the file (read back and assembled), captures/s, messages
lost on the bus (sent - received: newest-only publishers drop under congestion), recorder drops (received but
not written: its queue was full), joint states lost (sent - written), CPU of the recorder process (cores, from
process CPU time over the publishing window), disk MB/s and file MB per capture (file size over the camera
messages written, in captures). A second table writes 20 captures of each layout with no bus (nothing lost):
file and payload bytes per capture. Goal: zero drops at 10 Hz raw, and no more bytes per capture in the split
layout than inline.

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


def _capture_messages(frames: list[np.ndarray], i: int, layout: str) -> list[tuple[object, bytes, str]]:
    """(topic, payload, type name) of capture i as the camera service sends it: "split" = the two images on
    their own channels then the pixel-less pairing (today); "inline" = one StereoCapture holding both images
    (the layout before the per-camera channels)."""
    from bus import topics
    from bus.convert import joint_state_msg
    from bus.messages import StereoCapture
    from drivers.capture_encoding import encode_stereo_capture, raw_image_bytes, raw_image_parts

    stamp = time.time_ns()
    base = StereoCapture(capture_id=f"bench-{i:06d}", trigger_seq=i, trigger_stamp_ns=stamp, left_stamp_ns=stamp,
                         right_stamp_ns=stamp, exposure_us=100.0, flash_ms=0.2, source="bench",
                         left_frame_id="camera_left_optical_frame", right_frame_id="camera_right_optical_frame",
                         width=W, height=H)
    base.joint_state.CopyFrom(joint_state_msg(np.full(6, 0.001 * i), stamp))
    left = raw_image_parts(frames[i % len(frames)], stamp, base.left_frame_id)
    right = raw_image_parts(frames[(i + 1) % len(frames)], stamp, base.right_frame_id)
    name = StereoCapture.DESCRIPTOR.full_name
    if layout == "inline":
        return [(topics.CAMERA_STEREO, encode_stereo_capture(base, left, right), name)]
    return [(topics.CAMERA_LEFT_IMAGE, raw_image_bytes(left), "foxglove.RawImage"),
            (topics.CAMERA_RIGHT_IMAGE, raw_image_bytes(right), "foxglove.RawImage"),
            (topics.CAMERA_STEREO, encode_stereo_capture(base), name)]


def _publisher_main(hub: str, robot: str, duration_s: float, start_delay_s: float, layout: str, result_q) -> None:
    """Spawned process: publish captures at 10 Hz (two images each) and joint states at 100 Hz for duration_s."""
    from bus import topics
    from bus.messages import JointState
    from bus.node import Node
    from bus.session import BusConfig

    frames = _frames()
    node = Node("bench_drivers", BusConfig(robot=robot, hub=hub))
    sent = {"captures": 0, "joint": 0}
    try:
        pubs = {t: node.publisher(t) for t in (topics.CAMERA_LEFT_IMAGE, topics.CAMERA_RIGHT_IMAGE,
                                                 topics.CAMERA_STEREO)}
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
                for topic, payload, type_name in _capture_messages(frames, i // 10, layout):
                    pubs[topic].put_bytes(payload, type_name)
                sent["captures"] += 1
            i += 1
        time.sleep(0.3)   # let the last samples leave before the session closes
    finally:
        node.close()
        result_q.put(sent)


def _bus_run(out_dir: Path, backend: str, compression: str, jpeg: int, duration_s: float,
             layout: str = "split") -> list:
    import socket

    from bus import topics
    from bus.session import BusConfig
    from recorder.captures import recorded_captures
    from recorder.config import RecorderConfig
    from recorder.mcap_reader import iter_recording
    from recorder.recorder_node import RecorderNode

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    bus = BusConfig(robot="bench", hub=f"tcp/127.0.0.1:{port}")
    path = out_dir / f"bench_{backend}_{compression}_{jpeg}_{layout}.mcap"
    rec = RecorderNode(path, bus, RecorderConfig(backend=backend, compression=compression, jpeg_quality=jpeg,
                                                 min_free_disk_mb=500), role="hub")
    th = rec.run_in_thread()
    rec.ready.wait(10)
    ctx = multiprocessing.get_context("spawn")
    q = ctx.Queue()
    proc = ctx.Process(target=_publisher_main, args=(bus.hub, bus.robot, duration_s, 2.0, layout, q))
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
    keys = [t.key("bench") for t in (topics.CAMERA_LEFT_IMAGE, topics.CAMERA_RIGHT_IMAGE, topics.CAMERA_STEREO)]
    jk = topics.ARM_JOINT_STATE.key("bench")
    sent_msgs = sent["captures"] * (1 if layout == "inline" else 3)
    received = int(sum(c.get(f"{k}.received", 0) for k in keys))
    complete = sum(1 for _ in recorded_captures(iter_recording(rec.writer.paths)))   # whole captures in the file
    size = sum(p.stat().st_size for p in rec.writer.paths)
    # file bytes per capture's worth of written camera messages (lost halves of a capture do not inflate it)
    per_capture = int(sum(c.get(f"{k}.written", 0) for k in keys)) / (1 if layout == "inline" else 3)
    for p in rec.writer.paths:
        p.unlink()
    label = f"{layout} {backend} {'jpeg q%d' % jpeg if jpeg else compression}"
    return [label, sent["captures"], complete, complete / duration_s, sent_msgs - received,
            int(c.get("dropped_total", 0)), sent["joint"] - int(c.get(f"{jk}.written", 0)),
            (cpu1 - cpu0) / (t1 - t0), size / 1e6 / duration_s, size / max(per_capture, 1) / 1e6]


def _bytes_rows(out_dir: Path, n: int = 20) -> list:
    """Writers alone (no bus, nothing lost): file and payload bytes per capture of both layouts."""
    from bus import codec
    from recorder.mcap_writer import McapRecordWriter, McapWriterOptions

    frames = _frames()
    rows = []
    for layout in ("inline", "split"):
        for comp in ("none", "zstd"):
            path = out_dir / f"bytes_{layout}_{comp}.mcap"
            payload = 0
            with McapRecordWriter(path, McapWriterOptions(compression=comp, min_free_disk_mb=100)) as w:
                for i in range(n):
                    for k, (topic, data, name) in enumerate(_capture_messages(frames, i, layout)):
                        payload += len(data)
                        w.write(topic.key("bench"), name, "protobuf", codec.schema_for(name), data,
                                1_000_000_000 + i * 100_000_000 + k)
            rows.append([f"{layout} {comp}", n, str(round(path.stat().st_size / n)), str(round(payload / n))])
            path.unlink()
    return rows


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
    ap.add_argument("--layouts", nargs="+", default=["split", "inline"], choices=["split", "inline"],
                    help="split: images on their own channels + pairing (what the drivers send); inline: one "
                         "StereoCapture holding both images (the layout before); default both")
    ap.add_argument("--configs", type=int, default=6, help="run only the first N writer configurations")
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
            for layout in a.layouts:
                for backend, comp, jpeg in [("foxglove", "none", 0), ("foxglove", "zstd", 0),
                                            ("foxglove", "none", 90), ("mcap", "none", 0), ("mcap", "zstd", 0),
                                            ("mcap", "none", 90)][: a.configs]:
                    rows.append(_bus_run(out_dir, backend, comp, jpeg, a.duration_s, layout))
            print_table(f"record through the bus: captures of 2 x {W}x{H} RGB @ 10 Hz + joints @ 100 Hz, "
                        f"{a.duration_s:g} s, {os.cpu_count()} cores",
                        ["layout writer", "captures sent", "complete in file", "captures/s", "lost on bus",
                         "recorder drops", "joints lost", "CPU cores", "disk MB/s", "MB/capture"], rows,
                        packages=PACKAGES)
            print_table(f"bytes per capture, McapRecordWriter alone ({W}x{H} RGB pairs)",
                        ["layout compression", "captures", "file bytes/capture", "payload bytes/capture"],
                        _bytes_rows(out_dir), packages=PACKAGES)
        if not a.skip_writers:
            print_table("writers alone, same bytes (2 RawImage 4.67 MB + 10 JointState per step)",
                        ["writer", "ms/step", "frames/s"], _writer_rows(out_dir), packages=PACKAGES)
    finally:
        if a.out_dir is None:
            shutil.rmtree(out_dir, ignore_errors=True)
