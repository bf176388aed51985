"""Reading recordings back: one file, a split series, or a run directory, merged in log-time order."""
from __future__ import annotations

import heapq
import os
import re
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

from mcap.reader import make_reader


class RecordingReadError(ValueError):
    """A recording could not be opened or read (names the file)."""


@dataclass(frozen=True)
class RecordedMessage:
    """One message as stored: its channel's topic and schema, and the payload bytes."""

    topic: str
    schema_name: str
    schema_encoding: str
    schema_data: bytes
    message_encoding: str
    data: bytes
    log_time_ns: int
    publish_time_ns: int
    sequence: int


_SPLIT_RE = re.compile(r"^(?P<stem>.+)_(?P<index>\d{4})$")


def recording_files(path: str | os.PathLike) -> list[Path]:
    """The MCAP files of a recording.

    `path` may be one file; the base name of a split series (`run/recording.mcap` when only
    `run/recording_0000.mcap`, `..._0001.mcap` exist); a split file (its whole series is returned); or a
    directory (all `*.mcap` in it, sorted).
    """
    p = Path(path)
    if p.is_dir():
        files = sorted(p.glob("*.mcap"))
        if not files:
            raise RecordingReadError(f"{p}: directory holds no .mcap files")
        return files
    m = _SPLIT_RE.match(p.stem)
    if m:
        series = sorted(p.parent.glob(f"{m['stem']}_[0-9][0-9][0-9][0-9]{p.suffix}"))
        if series:
            return series
    if p.is_file():
        return [p]
    series = sorted(p.parent.glob(f"{p.stem}_[0-9][0-9][0-9][0-9]{p.suffix or '.mcap'}"))
    if series:
        return series
    raise RecordingReadError(f"{p}: no such recording (neither the file nor a split series {p.stem}_NNNN exists)")


def _iter_file(path: Path, topics: Sequence[str] | None, start_ns: int | None,
               end_ns: int | None) -> Iterator[RecordedMessage]:
    try:
        f = open(path, "rb")
    except OSError as e:
        raise RecordingReadError(f"{path}: {e}") from e
    with f:
        try:
            reader = make_reader(f)
            it = reader.iter_messages(topics=topics, starting_at=start_ns, ending_before=end_ns,
                                      log_time_order=True)
            for schema, channel, msg in it:
                yield RecordedMessage(
                    topic=channel.topic, schema_name=schema.name if schema else "",
                    schema_encoding=schema.encoding if schema else "", schema_data=schema.data if schema else b"",
                    message_encoding=channel.message_encoding, data=msg.data, log_time_ns=msg.log_time,
                    publish_time_ns=msg.publish_time, sequence=msg.sequence)
        except RecordingReadError:
            raise
        except Exception as e:  # the mcap reader raises many types for a damaged file
            raise RecordingReadError(
                f"{path}: not a readable, finalized MCAP file ({type(e).__name__}: {e}); "
                f"if the recorder was killed, salvage it with `blightscout recover {path} OUT.mcap`") from e


def iter_recording(path: str | os.PathLike | Iterable[str | os.PathLike], topics: Sequence[str] | None = None,
                   start_ns: int | None = None, end_ns: int | None = None) -> Iterator[RecordedMessage]:
    """Every message of a recording (all its files) in log-time order, optionally filtered.

    path: a recording (see `recording_files`), or a list of exact files.
    topics: exact topic names to keep (None = all). start_ns/end_ns: log-time range [start_ns, end_ns).
    """
    if isinstance(path, (str, os.PathLike)):
        files = recording_files(path)
    else:
        # an explicit list names exact files (a split file stands for itself, not its series)
        files = [f for p in path for f in ([Path(p)] if Path(p).is_file() else recording_files(p))]
    iters = [_iter_file(f, topics, start_ns, end_ns) for f in files]
    if len(iters) == 1:
        yield from iters[0]
    else:
        yield from heapq.merge(*iters, key=lambda m: m.log_time_ns)


def read_metadata(path: str | os.PathLike) -> dict[str, dict[str, str]]:
    """All metadata records of one finalized file (name -> key/value map; a later record of a name wins)."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        return {m.name: dict(m.metadata) for m in reader.iter_metadata()}


def read_attachments(path: str | os.PathLike) -> dict[str, tuple[str, bytes]]:
    """All attachments of one finalized file: name -> (media_type, data)."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        return {a.name: (a.media_type, a.data) for a in reader.iter_attachments()}
