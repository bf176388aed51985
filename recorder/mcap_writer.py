"""MCAP writing of bus messages: the same bytes that travelled on the bus, with their schema.

`McapRecordWriter.write(topic, schema_name, schema_encoding, schema_data, payload, log_time_ns)` appends one
message. Nothing is decoded or re-encoded, with ONE documented exception: `jpeg_quality > 0` re-encodes RGB/mono
`foxglove.RawImage` messages as JPEG (see `recorder.jpeg_reencode`), off by default.

Crash safety: the chunk in progress is closed and the file buffer flushed at least every `flush_interval_s`
(on the next write, or from `maybe_flush()` which the recorder node calls on a timer), so a `kill -9` loses at
most that much; `recorder.recover` salvages the rest. Splitting starts a new file when its size or its duration
(in message log time) reaches the limit, whichever comes first; every split file carries the same
metadata/attachments (config, calibration, software version) and, at close, per-topic counts as the metadata
record `recording_stats`. When the disk holding the file has less than `min_free_disk_mb` free, the file is
finalized and `DiskNearlyFullError` says so.

Two backends write identical records: foxglove-sdk's Rust writer (default, measured faster on raw bytes with
custom schemas: 2.7 vs 5.6 ms per 4.7 MB message uncompressed, 17.5 vs 21 ms zstd; benchmarks/record.py) and
the pure-Python `mcap` writer (the only one that stores publish_time and sequence as given).
"""
from __future__ import annotations

import dataclasses
import os
import shutil
import threading
import time
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

COMPRESSIONS = ("none", "lz4", "zstd")
BACKENDS = ("foxglove", "mcap")
STATS_METADATA_NAME = "recording_stats"
SPLIT_METADATA_NAME = "recording_split"
LIBRARY = "blightscout-recorder"


class RecorderError(RuntimeError):
    """A recording could not be written as asked."""


class DiskNearlyFullError(RecorderError):
    """The disk holding the recording has less free space than the configured minimum; the file was finalized."""


@dataclass
class McapWriterOptions:
    """How recordings are written (TOML section `[recorder.writer]`).

    compression: chunk compression, "none" | "lz4" | "zstd" (raw camera images barely compress: DATAPLANE §2.3).
    compression_level: 0 = the library default (zstd 3); only the foxglove backend honours other levels.
    chunk_size_bytes: target uncompressed chunk size; a kill loses at most the open chunk (also bounded by flush).
    flush_interval_s: close the open chunk and flush the file at least this often (0 < x <= 10 s).
    split_size_bytes: start a new file when the current one reaches this size; 0 = never.
    split_duration_s: start a new file when its messages span this much log time; 0 = never.
    jpeg_quality: 0 = store images as they came (default); 1..100 = re-encode RGB/mono RawImage as JPEG.
    min_free_disk_mb: stop recording (finalizing the file) when the disk has less than this free.
    backend: "foxglove" (foxglove-sdk's Rust writer, faster) or "mcap" (pure-Python mcap writer).
    """

    compression: str = "zstd"
    compression_level: int = 0
    chunk_size_bytes: int = 1 << 20
    flush_interval_s: float = 1.0
    split_size_bytes: int = 0
    split_duration_s: float = 0.0
    jpeg_quality: int = 0
    min_free_disk_mb: float = 500.0
    backend: str = "foxglove"

    def __post_init__(self) -> None:
        if self.compression not in COMPRESSIONS:
            raise ValueError(f"compression: must be one of {COMPRESSIONS}, got {self.compression!r}")
        if not 0 <= self.compression_level <= 22:
            raise ValueError(f"compression_level: must be in [0, 22], got {self.compression_level}")
        if self.chunk_size_bytes < 1024:
            raise ValueError(f"chunk_size_bytes: must be >= 1024, got {self.chunk_size_bytes}")
        if not 0 < self.flush_interval_s <= 10:
            raise ValueError(f"flush_interval_s: must be in (0, 10] s, got {self.flush_interval_s}")
        if self.split_size_bytes < 0:
            raise ValueError(f"split_size_bytes: must be >= 0 (0 = never split), got {self.split_size_bytes}")
        if self.split_duration_s < 0:
            raise ValueError(f"split_duration_s: must be >= 0 (0 = never split), got {self.split_duration_s}")
        if not 0 <= self.jpeg_quality <= 100:
            raise ValueError(f"jpeg_quality: must be in [0, 100] (0 = off), got {self.jpeg_quality}")
        if self.min_free_disk_mb < 0:
            raise ValueError(f"min_free_disk_mb: must be >= 0, got {self.min_free_disk_mb}")
        if self.backend not in BACKENDS:
            raise ValueError(f"backend: must be one of {BACKENDS}, got {self.backend!r}")

    @property
    def splitting(self) -> bool:
        return self.split_size_bytes > 0 or self.split_duration_s > 0


def message_encoding_for(schema_encoding: str) -> str:
    """The MCAP message encoding that goes with a schema encoding (MCAP well-known pairs)."""
    return {"protobuf": "protobuf", "jsonschema": "json", "ros2msg": "cdr", "flatbuffer": "flatbuffer"}.get(
        schema_encoding, schema_encoding)


def split_path(base: Path, index: int) -> Path:
    """`run/recording.mcap`, index 3 -> `run/recording_0003.mcap` (the name of split file `index`)."""
    return base.with_name(f"{base.stem}_{index:04d}{base.suffix or '.mcap'}")


class _FoxgloveFile:
    """One MCAP file written by foxglove-sdk: a private Context, one Channel per topic."""

    def __init__(self, path: Path, opts: McapWriterOptions):
        import foxglove
        from foxglove.mcap import MCAPCompression, MCAPWriteOptions

        self._foxglove = foxglove
        comp = {"none": None, "lz4": MCAPCompression.Lz4, "zstd": MCAPCompression.Zstd}[opts.compression]
        self._ctx = foxglove.Context()
        self._writer = foxglove.open_mcap(
            str(path), allow_overwrite=True, context=self._ctx,
            writer_options=MCAPWriteOptions(compression=comp, compression_level=opts.compression_level,
                                            chunk_size=opts.chunk_size_bytes, compression_threads=0))
        self._channels: dict[str, object] = {}

    def channel(self, topic: str, schema_name: str, schema_encoding: str, schema_data: bytes,
                message_encoding: str) -> object:
        ch = self._channels.get(topic)
        if ch is None:
            # an unknown type (no schema) gets an empty schema record: foxglove-sdk has no schemaless
            # channels except JSON; readers see name "" and encoding "" as for schema id 0
            schema = self._foxglove.Schema(name=schema_name, encoding=schema_encoding, data=schema_data)
            ch = self._foxglove.Channel(topic, schema=schema, message_encoding=message_encoding or "unknown",
                                        context=self._ctx)
            self._channels[topic] = ch
        return ch

    def write(self, ch: object, payload: bytes, log_time_ns: int, publish_time_ns: int, sequence: int) -> None:
        ch.log(payload, log_time=log_time_ns)  # foxglove-sdk stores publish_time = log_time, its own sequence

    def metadata(self, name: str, data: Mapping[str, str]) -> None:
        self._writer.write_metadata(name, dict(data))

    def attachment(self, name: str, media_type: str, data: bytes, log_time_ns: int) -> None:
        self._writer.attach(log_time=log_time_ns, create_time=log_time_ns, name=name, media_type=media_type,
                            data=data)

    def flush(self) -> None:
        self._writer.flush()

    def close(self) -> None:
        self._writer.close()
        for ch in self._channels.values():
            ch.close()


class _McapFile:
    """One MCAP file written by the pure-Python `mcap` writer."""

    def __init__(self, path: Path, opts: McapWriterOptions):
        from mcap.writer import CompressionType, Writer

        comp = {"none": CompressionType.NONE, "lz4": CompressionType.LZ4, "zstd": CompressionType.ZSTD}
        self._f = open(path, "wb")
        self._w = Writer(self._f, chunk_size=opts.chunk_size_bytes, compression=comp[opts.compression])
        self._w.start(profile="", library=LIBRARY)
        self._schemas: dict[tuple[str, str, bytes], int] = {}
        self._channels: dict[str, int] = {}

    def channel(self, topic: str, schema_name: str, schema_encoding: str, schema_data: bytes,
                message_encoding: str) -> int:
        cid = self._channels.get(topic)
        if cid is None:
            key = (schema_name, schema_encoding, schema_data)
            sid = self._schemas.get(key, 0 if not schema_name else None)
            if sid is None:
                sid = self._w.register_schema(schema_name, schema_encoding, schema_data)
                self._schemas[key] = sid
            cid = self._w.register_channel(topic, message_encoding, sid)
            self._channels[topic] = cid
        return cid

    def write(self, ch: int, payload: bytes, log_time_ns: int, publish_time_ns: int, sequence: int) -> None:
        self._w.add_message(ch, log_time=log_time_ns, publish_time=publish_time_ns, sequence=sequence,
                            data=payload)

    def metadata(self, name: str, data: Mapping[str, str]) -> None:
        self._w.add_metadata(name, dict(data))

    def attachment(self, name: str, media_type: str, data: bytes, log_time_ns: int) -> None:
        self._w.add_attachment(create_time=log_time_ns, log_time=log_time_ns, name=name, media_type=media_type,
                               data=data)

    def flush(self) -> None:
        self._w.flush()

    def close(self) -> None:
        self._w.finish()
        self._f.close()


@dataclass
class WriterStats:
    """What one writer has done so far (all files together)."""

    written: Counter = dataclasses.field(default_factory=Counter)   # topic -> messages written
    bytes_written: int = 0                                            # payload bytes
    files: list[Path] = dataclasses.field(default_factory=list)
    jpeg_reencoded: int = 0


class McapRecordWriter:
    """Writes bus messages (already-serialized bytes + schema) into one MCAP file or a split series.

    `path` is the file (no splitting) or the base name of the series `<stem>_0000.mcap`, `<stem>_0001.mcap`, ...
    Thread-safe: subscriber callbacks of several topics may call `write` concurrently. Use as a context manager
    or call `close()`; `close(extra_counts=...)` adds e.g. the recorder node's received/dropped counts to the
    final `recording_stats` metadata.
    """

    def __init__(self, path: str | os.PathLike, options: McapWriterOptions | None = None,
                 metadata: Mapping[str, Mapping[str, str]] | None = None,
                 attachments: Mapping[str, tuple[str, bytes]] | None = None):
        self.options = options or McapWriterOptions()
        self.base_path = Path(path)
        if not self.base_path.parent.is_dir():
            raise RecorderError(f"recording directory {self.base_path.parent} does not exist")
        self._lock = threading.RLock()
        self._metadata: dict[str, dict[str, str]] = {}
        for name, d in (metadata or {}).items():
            self._metadata[name] = _string_map(name, d)
        self._attachments: dict[str, tuple[str, bytes]] = dict(attachments or {})
        self._jpeg = None
        if self.options.jpeg_quality > 0:
            from recorder.jpeg_reencode import JpegReencoder
            self._jpeg = JpegReencoder(self.options.jpeg_quality)
        self.stats = WriterStats()
        self._file = None
        self._file_index = -1
        self._file_counts: Counter = Counter()
        self._file_first_ns: int | None = None
        self._last_flush = time.monotonic()
        self._sequences: Counter = Counter()
        self._latched: dict[str, tuple[str, str, bytes, bytes, str]] = {}   # topic -> latest latched message
        self._closed = False
        self._check_disk()
        self._open_next()

    # -- public -------------------------------------------------------------------------------------------------
    @property
    def paths(self) -> list[Path]:
        """Every file written so far, in order."""
        return list(self.stats.files)

    @property
    def current_path(self) -> Path:
        return self.stats.files[-1]

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """Store a metadata record in the current file and in every later split file."""
        with self._lock:
            self._metadata[name] = _string_map(name, data)
            self._file.metadata(name, self._metadata[name])

    def add_attachment(self, name: str, data: bytes, media_type: str = "application/octet-stream") -> None:
        """Store an attachment (config file, calibration YAML, ...) in the current and every later split file."""
        with self._lock:
            self._attachments[name] = (media_type, bytes(data))
            self._file.attachment(name, media_type, bytes(data), time.time_ns())

    def write(self, topic: str, schema_name: str, schema_encoding: str, schema_data: bytes, payload: bytes,
              log_time_ns: int, publish_time_ns: int | None = None, message_encoding: str | None = None,
              latched: bool = False) -> None:
        """Append one message: `payload` exactly as it travelled (unless JPEG re-encoding is on).

        latched: the topic holds state (calibration, static transforms, the robot description): its latest
        message is written again at the start of every later split file, so each file stands on its own."""
        if not isinstance(log_time_ns, int) or log_time_ns < 0:
            raise ValueError(f"log_time_ns: must be a non-negative int (ns), got {log_time_ns!r} on {topic}")
        if self._jpeg is not None:
            converted = self._jpeg.convert(schema_name, schema_encoding, schema_data, payload)
            if converted is not None:
                schema_name, schema_data, payload = converted
                self.stats.jpeg_reencoded += 1
        menc = message_encoding if message_encoding is not None else message_encoding_for(schema_encoding)
        with self._lock:
            if self._closed:
                raise RecorderError(f"write to closed recording {self.base_path} ({topic})")
            if self._should_split(len(payload), log_time_ns):
                self._close_file()
                self._check_disk()
                self._open_next()
                for t, rec in list(self._latched.items()):   # the new file starts with the latest state
                    if t != topic:
                        self._write_locked(t, *rec[:4], log_time_ns, log_time_ns, rec[4])
            if latched:
                self._latched[topic] = (schema_name, schema_encoding, schema_data, payload, menc)
            self._write_locked(topic, schema_name, schema_encoding, schema_data, payload, log_time_ns,
                               log_time_ns if publish_time_ns is None else publish_time_ns, menc)
            self._maybe_flush_locked()

    def _write_locked(self, topic: str, schema_name: str, schema_encoding: str, schema_data: bytes,
                      payload: bytes, log_time_ns: int, publish_time_ns: int, menc: str) -> None:
        if self._file_first_ns is None:
            self._file_first_ns = log_time_ns
        ch = self._file.channel(topic, schema_name, schema_encoding, schema_data, menc)
        seq = self._sequences[topic]
        self._sequences[topic] = seq + 1
        self._file.write(ch, payload, log_time_ns, publish_time_ns, seq)
        self._file_counts[topic] += 1
        self._file_bytes += len(payload)
        self.stats.written[topic] += 1
        self.stats.bytes_written += len(payload)

    def maybe_flush(self) -> None:
        """Flush if `flush_interval_s` has passed since the last flush (call on a timer when topics are quiet)."""
        with self._lock:
            if not self._closed:
                self._maybe_flush_locked()

    def flush(self) -> None:
        """Close the chunk in progress and flush the file now; then check the free disk space."""
        with self._lock:
            if self._closed:
                return
            self._file.flush()
            self._last_flush = time.monotonic()
            self._check_disk_while_open()

    def close(self, extra_counts: Mapping[str, Mapping[str, int]] | None = None) -> None:
        """Finalize the current file (summary, index, footer). `extra_counts`: {"received": {topic: n}, ...}."""
        with self._lock:
            if self._closed:
                return
            self._close_file(extra_counts)
            self._closed = True

    def __enter__(self) -> McapRecordWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- internals ----------------------------------------------------------------------------------------------
    def _open_next(self) -> None:
        self._file_index += 1
        path = split_path(self.base_path, self._file_index) if self.options.splitting else self.base_path
        cls = _FoxgloveFile if self.options.backend == "foxglove" else _McapFile
        try:
            self._file = cls(path, self.options)
        except OSError as e:
            raise RecorderError(f"cannot create recording {path}: {e}") from e
        self.stats.files.append(path)
        self._file_counts = Counter()
        self._file_first_ns = None
        self._file_bytes = 0
        if self.options.splitting:
            self._file.metadata(SPLIT_METADATA_NAME, {"index": str(self._file_index), "base": self.base_path.name})
        for name, d in self._metadata.items():
            self._file.metadata(name, d)
        now = time.time_ns()
        for name, (media_type, data) in self._attachments.items():
            self._file.attachment(name, media_type, data, now)

    def _close_file(self, extra_counts: Mapping[str, Mapping[str, int]] | None = None) -> None:
        stats = {f"{t}.written": str(n) for t, n in sorted(self._file_counts.items())}
        stats.update({f"{t}.written_total": str(n) for t, n in sorted(self.stats.written.items())})
        for kind, counts in (extra_counts or {}).items():
            stats.update({f"{t}.{kind}": str(int(n)) for t, n in sorted(counts.items())})
        stats["messages"] = str(sum(self._file_counts.values()))
        stats["jpeg_reencoded_total"] = str(self.stats.jpeg_reencoded)
        self._file.metadata(STATS_METADATA_NAME, stats)
        self._file.close()

    def _should_split(self, nbytes: int, log_time_ns: int) -> bool:
        o = self.options
        if not o.splitting or not self._file_counts:
            return False
        if o.split_size_bytes and self._file_bytes + nbytes > o.split_size_bytes:
            return True
        if o.split_duration_s and self._file_first_ns is not None and \
                log_time_ns - self._file_first_ns >= int(o.split_duration_s * 1e9):
            return True
        return False

    def _maybe_flush_locked(self) -> None:
        if time.monotonic() - self._last_flush >= self.options.flush_interval_s:
            self._file.flush()
            self._last_flush = time.monotonic()
            self._check_disk_while_open()

    def _free_mb(self) -> float:
        return shutil.disk_usage(self.base_path.parent).free / 1e6

    def _check_disk(self) -> None:
        free = self._free_mb()
        if free < self.options.min_free_disk_mb:
            raise DiskNearlyFullError(
                f"recording to {self.base_path} refused: only {free:.0f} MB free on {self.base_path.parent} "
                f"(min_free_disk_mb = {self.options.min_free_disk_mb:g})")

    def _check_disk_while_open(self) -> None:
        free = self._free_mb()
        if free < self.options.min_free_disk_mb:
            path = self.current_path
            self._close_file()
            self._closed = True
            raise DiskNearlyFullError(
                f"recording stopped: only {free:.0f} MB free on {self.base_path.parent} "
                f"(min_free_disk_mb = {self.options.min_free_disk_mb:g}); {path} was finalized and is complete "
                f"up to this point ({sum(self.stats.written.values())} messages)")


def _string_map(name: str, d: Mapping[str, object]) -> dict[str, str]:
    out = {}
    for k, v in d.items():
        if not isinstance(k, str):
            raise ValueError(f"metadata {name!r}: keys must be str, got {k!r}")
        out[k] = v if isinstance(v, str) else str(v)
    return out
