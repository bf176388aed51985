"""A recording process that is killed with SIGKILL by the test (tests/recorder/test_recorder_crash.py).

Writes joint states (small) and 200 KB image-like messages forever; every `--flush-every` messages it
flushes the writer and then prints `flushed <n>` (n = messages written before that flush) on stdout.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from bus import codec  # noqa: E402
from bus.messages import JointState, RawImage  # noqa: E402
from recorder.mcap_writer import McapRecordWriter, McapWriterOptions  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("path")
    ap.add_argument("--backend", default="foxglove")
    ap.add_argument("--compression", default="zstd")
    ap.add_argument("--flush-every", type=int, default=150)
    a = ap.parse_args()
    opts = McapWriterOptions(backend=a.backend, compression=a.compression, min_free_disk_mb=1,
                             flush_interval_s=10, chunk_size_bytes=4 << 20)
    w = McapRecordWriter(a.path, opts)
    js_schema, img_schema = codec.schema_for("blightscout.JointState"), codec.schema_for("foxglove.RawImage")
    img = bytes(range(256)) * 800
    i = 0
    while True:
        if i % 10 == 0:
            payload = RawImage(width=320, height=200, encoding="rgb8", step=960, frame_id=str(i),
                               data=img).SerializeToString()
            w.write("cam", "foxglove.RawImage", "protobuf", img_schema, payload, 1_000_000 + i)
        else:
            payload = JointState(seq=i, position=[0.01 * i] * 6).SerializeToString()
            w.write("js", "blightscout.JointState", "protobuf", js_schema, payload, 1_000_000 + i)
        i += 1
        if i % a.flush_every == 0:
            w.flush()
            print(f"flushed {i}", flush=True)


if __name__ == "__main__":
    main()
