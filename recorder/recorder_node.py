"""The recorder node: every bus topic (or an include/exclude selection) into MCAP, the bytes as they travelled.

One wildcard subscription (`blightscout/<robot>/**`, FIFO) hands each sample to a byte-bounded queue; a
writer thread drains it into `McapRecordWriter`. Received = delivered to the recorder by the bus; dropped =
received but not written because the queue was full (the writer could not keep up), counted per topic; both
are published on `recorder/status` every `status_period_s` and stored in the file's `recording_stats`
metadata at close. The schema of each message comes from its Zenoh attachment (the full protobuf type name)
through `bus.codec.schema_for`; a type the bus does not know is recorded schemaless and counted. Queries
(arm/goal, camera/capture) are request/reply, not streams, and are not recorded; their effects (status,
captures) are. The recorder does not record its own status topic.

Latched topics (`bus.topics`: camera calibrations, static transforms) are fetched from their publishers when
the recorder starts, and their latest message is repeated at the start of every split file, so a short or
late-started recording, and each split file alone, has them. A `*.urdf` attachment is also written as a ROS
`robot_description` channel (recorder/robot_description.py) so Foxglove and Rerun draw the arm from the file.

SIGINT/SIGTERM (in `record_main`, or `spawn_process`) set the stop event: the queue is drained and the file
finalized. A disk that gets nearly full stops the recording with a clear message (status state "fault").
"""
from __future__ import annotations

import argparse
import dataclasses
import fnmatch
import importlib.metadata
import logging
import platform
import signal
import subprocess
import threading
import time
from collections import Counter, deque
from collections.abc import Mapping
from pathlib import Path

from bus import codec, topics
from bus.latched import fetch_latched
from bus.messages import Counter as CounterMsg
from bus.messages import NodeStatus
from bus.node import Node, now_ns
from bus.session import BusConfig
from recorder import robot_description as rd
from recorder.config import RecorderConfig
from recorder.mcap_writer import DiskNearlyFullError, McapRecordWriter, RecorderError

log = logging.getLogger(__name__)


def software_metadata() -> dict[str, str]:
    """Versions of this software and the libraries that shape the data (stored as MCAP metadata `software`)."""
    out = {"python": platform.python_version(), "platform": platform.platform()}
    for pkg in ("blightscout", "eclipse-zenoh", "protobuf", "mcap", "foxglove-sdk", "numpy", "opencv-python-headless"):
        try:
            out[pkg] = importlib.metadata.version(pkg)
        except importlib.metadata.PackageNotFoundError:
            pass
    try:
        repo = Path(__file__).resolve().parents[1]
        rev = subprocess.run(["git", "-C", str(repo), "rev-parse", "HEAD"], capture_output=True, text=True,
                             timeout=2)
        if rev.returncode == 0:
            out["git_commit"] = rev.stdout.strip()
            dirty = subprocess.run(["git", "-C", str(repo), "status", "--porcelain", "--untracked-files=no"],
                                   capture_output=True, text=True, timeout=2)
            out["git_dirty"] = str(bool(dirty.stdout.strip())).lower()
    except (OSError, subprocess.SubprocessError):
        pass
    return out


MEDIA_TYPES = {".toml": "application/toml", ".yaml": "application/yaml", ".yml": "application/yaml",
               ".json": "application/json", ".urdf": "application/xml", ".xml": "application/xml",
               ".txt": "text/plain", ".npz": "application/octet-stream"}


def file_attachments(paths) -> dict[str, tuple[str, bytes]]:
    """Attachments (name -> (media type, bytes)) for files to store in the recording: calibration YAMLs, the
    URDF (the viewer draws the arm from a `*.urdf` attachment), hand-eye TOML... Names are the file names."""
    out: dict[str, tuple[str, bytes]] = {}
    for p in map(Path, paths):
        try:
            data = p.read_bytes()
        except OSError as e:
            raise RecorderError(f"cannot attach {p}: {e}") from e
        if p.name in out:
            raise RecorderError(f"two attachments are named {p.name!r}; rename one of them")
        out[p.name] = (MEDIA_TYPES.get(p.suffix.lower(), "application/octet-stream"), data)
    return out


class TopicSelector:
    """include/exclude globs over full keys and keys below the robot (`drivers/camera/*`)."""

    def __init__(self, robot: str, include: list[str], exclude: list[str]):
        self.prefix = f"{topics.PREFIX}/{robot}/"
        self.include, self.exclude = list(include), list(exclude)
        self._cache: dict[str, bool] = {}

    def _match(self, key: str, patterns: list[str]) -> bool:
        rel = key[len(self.prefix):] if key.startswith(self.prefix) else key
        return any(fnmatch.fnmatchcase(key, p) or fnmatch.fnmatchcase(rel, p) for p in patterns)

    def __call__(self, key: str) -> bool:
        ok = self._cache.get(key)
        if ok is None:
            ok = (not self.include or self._match(key, self.include)) and not self._match(key, self.exclude)
            self._cache[key] = ok
        return ok


class _ByteQueue:
    """FIFO of (key, payload, type_name, stamp) bounded by total payload bytes; put never blocks."""

    def __init__(self, max_bytes: int):
        self.max_bytes = max_bytes
        self.bytes = 0
        self._q: deque = deque()
        self._cv = threading.Condition()

    def put(self, item: tuple[str, bytes, str, int]) -> bool:
        n = len(item[1])
        with self._cv:
            if self._q and self.bytes + n > self.max_bytes:
                return False
            self._q.append(item)
            self.bytes += n
            self._cv.notify()
            return True

    def get(self, timeout: float) -> tuple[str, bytes, str, int] | None:
        with self._cv:
            if not self._q:
                self._cv.wait(timeout)
            if not self._q:
                return None
            item = self._q.popleft()
            self.bytes -= len(item[1])
            return item

    def __len__(self) -> int:
        return len(self._q)


class RecorderNode(Node):
    """Records the bus into `output` (a file, or the base name of a split series)."""

    def __init__(self, output: str | Path, bus: BusConfig | None = None, config: RecorderConfig | None = None,
                 metadata: Mapping[str, Mapping[str, str]] | None = None,
                 attachments: Mapping[str, tuple[str, bytes]] | None = None, name: str = "recorder",
                 role: str = "member", duration_s: float | None = None):
        super().__init__(name, bus, role)
        self.output = Path(output)
        self.config = config or RecorderConfig()
        self.duration_s = duration_s
        md = {"software": software_metadata(),
              "recorder_config": {k: str(v) for k, v in dataclasses.asdict(self.config).items()},
              "bus": {"robot": self.bus.robot, "hub": self.bus.hub}}
        md.update(metadata or {})
        self._metadata, self._attachments = md, dict(attachments or {})
        self.received: Counter = Counter()
        self.dropped: Counter = Counter()
        self.unknown_type: Counter = Counter()
        self.writer: McapRecordWriter | None = None
        self.error: str = ""
        self.ready = threading.Event()       # set once subscribed (tests wait on it)
        self._queue = _ByteQueue(int(self.config.queue_max_mb * 1e6))
        self._selector = TopicSelector(self.bus.robot, self.config.include, self.config.exclude)
        self._own_status = topics.RECORDER_STATUS.key(self.bus.robot)
        self._accepting = False
        self._writer_thread: threading.Thread | None = None
        self._writer_done = threading.Event()
        self._status_pub = None
        self._latched_keys: dict[str, bool] = {}
        self._started = time.monotonic()

    # -- node lifecycle ------------------------------------------------------------------------------------------
    def setup(self) -> None:
        self.writer = McapRecordWriter(self.output, self.config.writer_options(), self._metadata, self._attachments)
        self._status_pub = self.publisher(topics.RECORDER_STATUS)
        self._accepting = True
        self._writer_thread = threading.Thread(target=self._write_loop, name=f"{self.name}:writer", daemon=True)
        self._writer_thread.start()
        self.subscribe_raw(topics.all_keys(self.bus.robot), self._on_sample, newest_only=False, capacity=8192)
        self._write_robot_description()
        # state published before we started (calibration, static transforms): ask its publishers for it
        for key, payload, type_name in fetch_latched(self.session, self.bus.robot):
            self._on_sample(key, payload, type_name, now_ns())
        self._started = time.monotonic()
        self.ready.set()
        log.info("recording %s to %s", topics.all_keys(self.bus.robot), self.output)

    def spin(self) -> None:
        next_status = time.monotonic()
        while not self.stop_event.wait(0.05):
            now = time.monotonic()
            if now >= next_status:
                self._publish_status("running")
                next_status = now + self.config.status_period_s
            if self.duration_s is not None and now - self._started >= self.duration_s:
                break
            if self._writer_done.is_set():   # the writer stopped on its own (disk full)
                break

    def teardown(self) -> None:
        self._accepting = False
        self._writer_done_wait()
        if self.writer is not None:
            try:
                self.writer.close(extra_counts={"received": dict(self.received),
                                                "dropped": {k: self.dropped[k] for k in self.received}})
            except RecorderError as e:
                self.error = self.error or str(e)
        self._publish_status("fault" if self.error else "stopped")

    def _write_robot_description(self) -> None:
        """The first `*.urdf` attachment as a latched ROS `robot_description` channel (recorder/robot_description.py)."""
        urdf = next((data for name, (_, data) in sorted(self._attachments.items()) if name.endswith(".urdf")), None)
        if urdf is None:
            return
        self.writer.write(rd.robot_description_key(self.bus.robot), rd.SCHEMA_NAME, rd.SCHEMA_ENCODING,
                          rd.SCHEMA_DATA, rd.string_cdr(urdf.decode("utf-8", "replace")), now_ns(),
                          message_encoding=rd.MESSAGE_ENCODING, latched=True)

    def _is_latched(self, key: str) -> bool:
        latched = self._latched_keys.get(key)
        if latched is None:
            t = topics.by_key(key)
            latched = self._latched_keys[key] = bool(t is not None and t.latched)
        return latched

    # -- data path -----------------------------------------------------------------------------------------------
    def _on_sample(self, key: str, payload: bytes, type_name: str, stamp_ns: int) -> None:
        if not self._accepting or key == self._own_status or not self._selector(key):
            return
        self.received[key] += 1
        if not self._queue.put((key, payload, type_name, stamp_ns)):
            self.dropped[key] += 1

    def _write_loop(self) -> None:
        w = self.writer
        try:
            while True:
                item = self._queue.get(timeout=0.1)
                if item is None:
                    if not self._accepting:
                        return          # stopping, and everything queued is written
                    w.maybe_flush()
                    continue
                key, payload, type_name, stamp_ns = item
                try:
                    schema = codec.schema_for(type_name) if type_name else b""
                    sname, senc = (type_name, "protobuf") if schema else ("", "")
                except codec.CodecError:
                    schema, sname, senc = b"", "", ""
                if not schema:
                    self.unknown_type[key] += 1
                w.write(key, sname, senc, schema, payload, stamp_ns,
                        message_encoding="protobuf" if type_name else "", latched=self._is_latched(key))
        except DiskNearlyFullError as e:
            self.error = str(e)
            log.error("%s", e)
            print(f"recorder: {e}", flush=True)
            self._accepting = False
        except Exception as e:  # noqa: BLE001 - report, never die silently
            self.error = f"{type(e).__name__}: {e}"
            log.exception("recorder writer failed")
            self._accepting = False
        finally:
            self._writer_done.set()

    def _writer_done_wait(self) -> None:
        if self._writer_thread is not None:
            self._writer_thread.join()

    # -- status --------------------------------------------------------------------------------------------------
    def status_counters(self) -> dict[str, float]:
        """Flat counters: `<key>.received`, `<key>.dropped`, `<key>.written`, totals, queue and file size."""
        out: dict[str, float] = {}
        written = self.writer.stats.written if self.writer else Counter()
        for k in sorted(set(self.received) | set(written)):
            out[f"{k}.received"] = self.received[k]
            out[f"{k}.dropped"] = self.dropped[k]
            out[f"{k}.written"] = written[k]
        out["received_total"] = sum(self.received.values())
        out["dropped_total"] = sum(self.dropped.values())
        out["written_total"] = sum(written.values())
        out["queue_messages"] = len(self._queue)
        out["queue_bytes"] = self._queue.bytes
        out["bytes_written"] = self.writer.stats.bytes_written if self.writer else 0
        out["files"] = len(self.writer.paths) if self.writer else 0
        return out

    def _publish_status(self, state: str) -> None:
        if self._status_pub is None or self.session is None or self.session.is_closed():
            return
        msg = NodeStatus(stamp_ns=now_ns(), node=self.name, state=state,
                         message=self.error or (str(self.writer.current_path) if self.writer else ""))
        for k, v in self.status_counters().items():
            msg.counters.append(CounterMsg(name=k, value=float(v)))
        try:
            self._status_pub.put(msg)
        except Exception:  # noqa: BLE001 - status is best effort during shutdown
            pass


def make_recorder(output: str, hub: str, robot: str = "sim", config: dict | None = None,
                  duration_s: float | None = None) -> RecorderNode:
    """Factory for `bus.node.spawn_process("recorder.recorder_node:make_recorder", ...)` (plain arguments)."""
    return RecorderNode(output, BusConfig(robot=robot, hub=hub), RecorderConfig(**(config or {})),
                        duration_s=duration_s)


def apply_record_flags(cfg: RecorderConfig, args: argparse.Namespace) -> RecorderConfig:
    """The `blightscout record` flags (include/exclude/compression/jpeg/split...) over the config section."""
    changes: dict = {}
    if getattr(args, "include", None):
        changes["include"] = list(cfg.include) + list(args.include)
    if getattr(args, "exclude", None):
        changes["exclude"] = list(cfg.exclude) + list(args.exclude)
    if getattr(args, "compression", None):
        changes["compression"] = args.compression
    if getattr(args, "jpeg", False) and cfg.jpeg_quality == 0:
        changes["jpeg_quality"] = 90
    if getattr(args, "split_size_mb", None) is not None:
        changes["split_size_mb"] = args.split_size_mb
    if getattr(args, "split_duration_s", None) is not None:
        changes["split_duration_s"] = args.split_duration_s
    return dataclasses.replace(cfg, **changes)


def record_main(args: argparse.Namespace, bus: BusConfig, config: RecorderConfig, config_text: str = "",
                attachments: Mapping[str, tuple[str, bytes]] | None = None) -> int:
    """`blightscout record OUT.mcap [--include P] [--exclude P] [--compression C] [--jpeg] [--split-size-mb N]
    [--split-duration-s S] [--duration S]`: record until Ctrl-C/SIGTERM (or --duration), then finalize.

    `config_text`: the resolved TOML, stored as attachment `config.toml`. Returns 0, or 1 when the recording
    stopped on an error (disk nearly full), with the message printed.
    """
    cfg = apply_record_flags(config, args)
    att = dict(attachments or {})
    if config_text:
        att["config.toml"] = ("application/toml", config_text.encode())
    node = RecorderNode(args.output, bus, cfg, attachments=att, duration_s=getattr(args, "duration", None),
                        role="auto")   # first on the host: it is the hub the others find

    def on_signal(signum, frame) -> None:  # noqa: ARG001
        node.stop()

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        node.run()
    except RecorderError as e:        # could not even start (directory missing, disk nearly full)
        print(f"recording not started: {e}")
        return 1
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    c = node.status_counters()
    files = ", ".join(str(p) for p in (node.writer.paths if node.writer else []))
    print(f"recorded {int(c['written_total'])} messages ({int(c['dropped_total'])} dropped) to {files}")
    if node.error:
        print(f"recording stopped: {node.error}")
        return 1
    return 0
