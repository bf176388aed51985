"""recover on damaged inputs: a chunk whose CRC fails, a zero-filled tail, the end of a finalized file.

Files are written by the independent `mcap` writer (uncompressed chunks, so bytes can be damaged on purpose)
and read back by its reader.
"""
from __future__ import annotations

import struct

from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from recorder.recover import recover

N = 30


def _write(path):
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=300, compression=CompressionType.NONE)
        w.start(profile="", library="test")
        sid = w.register_schema(name="raw", encoding="", data=b"")
        cid = w.register_channel(topic="/t", message_encoding="raw", schema_id=sid)
        for i in range(N):
            w.add_message(cid, log_time=1000 + i, publish_time=1000 + i, data=f"payload-{i:03d}".encode())
        w.finish()
    with open(path, "rb") as f:
        return sorted(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)


def _messages(path) -> list[bytes]:
    with open(path, "rb") as f:
        return [m.data for _, _, m in make_reader(f).iter_messages()]


def test_a_chunk_with_a_crc_mismatch_is_counted_named_and_salvaged(tmp_path):
    src, out = tmp_path / "in.mcap", tmp_path / "out.mcap"
    chunks = _write(src)
    data = bytearray(src.read_bytes())
    pos = data.index(b"payload-013")
    data[pos + 2] ^= 0x20  # "paYload-013": the chunk still parses, its CRC no longer matches
    src.write_bytes(bytes(data))
    hit = next(c for c in chunks if c.chunk_start_offset <= pos < c.chunk_start_offset + c.chunk_length)
    rep = recover(src, out)
    assert rep.damaged_chunks == 1 and rep.complete_chunks == len(chunks)
    assert f"chunk at offset {hit.chunk_start_offset}: CRC mismatch; salvaged what parses" in rep.problems
    assert rep.total_messages == N and b"paYload-013" in _messages(out)


def test_a_zero_filled_tail_ends_the_salvage_where_it_starts(tmp_path):
    """A file system that zero-fills a killed writer's preallocated tail: the records before it come back,
    the first zero byte is named as an invalid opcode."""
    src, out = tmp_path / "in.mcap", tmp_path / "out.mcap"
    chunks = _write(src)
    keep = chunks[2]
    cut = keep.chunk_start_offset + keep.chunk_length
    src.write_bytes(src.read_bytes()[:cut] + bytes(4096))
    rep = recover(src, out)
    assert f"invalid opcode 0 at offset {cut}: the rest is unreadable" in rep.problems
    expected = [f"payload-{i:03d}".encode() for i in range(N) if 1000 + i <= keep.message_end_time]
    assert _messages(out) == expected and rep.bytes_used == cut and rep.bytes_lost == 4096


def test_a_finalized_file_is_used_up_to_its_data_end(tmp_path):
    """bytes_used of a finalized file is where its data section ends (the summary section begins)."""
    src, out = tmp_path / "in.mcap", tmp_path / "out.mcap"
    _write(src)
    raw = src.read_bytes()
    footer = len(raw) - 8 - 29  # Footer record: opcode, u64 length 20, summary_start, summary_offset_start, crc
    assert raw[footer] == 0x02
    (summary_start,) = struct.unpack_from("<Q", raw, footer + 9)
    rep = recover(src, out)
    assert rep.had_footer and rep.bytes_lost == 0 and rep.bytes_used == summary_start
    assert rep.total_messages == N


def test_a_malformed_record_is_skipped_and_named(tmp_path):
    """A metadata record whose inner map length runs past the record: skipped with its offset and opcode, the
    messages around it kept."""
    src, out = tmp_path / "in.mcap", tmp_path / "out.mcap"
    with open(src, "wb") as f:
        w = Writer(f, chunk_size=300, compression=CompressionType.NONE)
        w.start(profile="", library="test")
        sid = w.register_schema(name="raw", encoding="", data=b"")
        cid = w.register_channel(topic="/t", message_encoding="raw", schema_id=sid)
        w.add_message(cid, log_time=1, publish_time=1, data=b"before")
        w.add_metadata("damaged-meta", {"k": "v"})
        w.add_message(cid, log_time=2, publish_time=2, data=b"after")
        w.finish()
    data = bytearray(src.read_bytes())
    name = data.index(b"damaged-meta")
    record = name - 4 - 9  # opcode, u64 record length, u32 name length, then the name
    assert data[record] == 0x0C
    struct.pack_into("<I", data, name + len(b"damaged-meta"), 10**6)  # the map's byte length: far too long
    src.write_bytes(bytes(data))
    rep = recover(src, out)
    assert f"record (opcode 12) at offset {record} is malformed; skipped" in rep.problems
    assert _messages(out) == [b"before", b"after"] and rep.metadata_records == 0
