"""The `[recorder]` config section: what the recorder node records and how it writes it."""
from __future__ import annotations

from dataclasses import dataclass, field

from recorder.mcap_writer import McapWriterOptions


@dataclass
class RecorderConfig:
    """Recorder node options (TOML section `[recorder]`).

    include: key-expression globs (fnmatch) of topics to record, matched against the full key
        (`blightscout/<robot>/drivers/arm/joint_state`) and the key below the robot (`drivers/arm/joint_state`);
        empty = every topic of the robot.
    exclude: globs of topics NOT to record (applied after include).
    queue_max_mb: bytes of received-but-unwritten messages the recorder holds before it drops (and counts) new
        ones; about 1-2 s of data (two 1440x1080 RGB streams at 10 Hz are ~93 MB/s).
    status_period_s: how often the recorder publishes its status (received/dropped/written per topic).
    compression, compression_level, chunk_size_bytes, flush_interval_s, jpeg_quality, min_free_disk_mb, backend:
        see `recorder.mcap_writer.McapWriterOptions`.
    split_size_mb, split_duration_s: start a new file at this size / log-time span; 0 = never.
    """

    include: list[str] = field(default_factory=list)
    exclude: list[str] = field(default_factory=list)
    queue_max_mb: float = 256.0
    status_period_s: float = 1.0
    compression: str = "zstd"
    compression_level: int = 0
    chunk_size_bytes: int = 1 << 20
    flush_interval_s: float = 1.0
    split_size_mb: float = 0.0
    split_duration_s: float = 0.0
    jpeg_quality: int = 0
    min_free_disk_mb: float = 500.0
    backend: str = "foxglove"

    def __post_init__(self) -> None:
        if self.queue_max_mb <= 0:
            raise ValueError(f"queue_max_mb: must be > 0, got {self.queue_max_mb}")
        if not 0.05 <= self.status_period_s <= 60:
            raise ValueError(f"status_period_s: must be in [0.05, 60] s, got {self.status_period_s}")
        if self.split_size_mb < 0:
            raise ValueError(f"split_size_mb: must be >= 0 (0 = never split), got {self.split_size_mb}")
        for name in ("include", "exclude"):
            v = getattr(self, name)
            if not isinstance(v, list) or not all(isinstance(p, str) and p for p in v):
                raise ValueError(f"{name}: must be a list of non-empty glob strings, got {v!r}")
        self.writer_options()  # validates the writer fields with their own messages

    def writer_options(self) -> McapWriterOptions:
        return McapWriterOptions(
            compression=self.compression, compression_level=self.compression_level,
            chunk_size_bytes=self.chunk_size_bytes, flush_interval_s=self.flush_interval_s,
            split_size_bytes=int(self.split_size_mb * 1e6), split_duration_s=self.split_duration_s,
            jpeg_quality=self.jpeg_quality, min_free_disk_mb=self.min_free_disk_mb, backend=self.backend)
