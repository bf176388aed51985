"""McapRecordWriter: same bytes, schemas, splitting, metadata/attachments, counts, disk guard, JPEG option."""
from __future__ import annotations

import shutil
from collections import namedtuple

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from bus import codec
from bus.messages import JointState, RawImage, StereoCapture
from recorder.info import format_info, info_main, recording_info
from recorder.mcap_reader import iter_recording, read_attachments, read_metadata, recording_files
from recorder.mcap_writer import (STATS_METADATA_NAME, DiskNearlyFullError, McapRecordWriter, McapWriterOptions,
                                  RecorderError)

JS = "blightscout.JointState"


def _js(i: int) -> bytes:
    return JointState(stamp_ns=i, seq=i, position=[0.1 * i, 0, 0, 0, 0, 0]).SerializeToString()


@pytest.mark.parametrize("backend", ["foxglove", "mcap"])
def test_bytes_and_schema_are_stored_unchanged_and_decode_independently(tmp_path, backend):
    p = tmp_path / "r.mcap"
    payloads = [_js(i) for i in range(20)]
    with McapRecordWriter(p, McapWriterOptions(backend=backend, min_free_disk_mb=1)) as w:
        for i, b in enumerate(payloads):
            w.write("blightscout/t/drivers/arm/joint_state", JS, "protobuf", codec.schema_for(JS), b, 100 + i)
    got = list(iter_recording(p))
    assert [m.data for m in got] == payloads
    assert {m.schema_name for m in got} == {JS} and got[0].message_encoding == "protobuf"
    # an independent protobuf decoder (mcap-protobuf-support) reads it from the stored FileDescriptorSet
    with open(p, "rb") as f:
        decoded = [m for _, _, _, m in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages()]
    assert [d.seq for d in decoded] == list(range(20))
    assert read_metadata(p)[STATS_METADATA_NAME]["blightscout/t/drivers/arm/joint_state.written"] == "20"


@pytest.mark.parametrize("split", [{"split_size_bytes": 2000}, {"split_duration_s": 0.25},
                                   {"split_size_bytes": 10**9, "split_duration_s": 0.1}])
def test_split_files_together_hold_everything(tmp_path, split):
    base = tmp_path / "rec.mcap"
    opts = McapWriterOptions(min_free_disk_mb=1, **split)
    with McapRecordWriter(base, opts, metadata={"software": {"version": "0.1.0"}},
                          attachments={"config.toml": ("application/toml", b"[run]\n")}) as w:
        for i in range(300):      # 1 kHz log time: 0.3 s
            w.write("js", JS, "protobuf", codec.schema_for(JS), _js(i), 1_000_000_000 + i * 1_000_000)
    files = recording_files(base)
    assert len(files) >= 2 and files == w.paths and all(f.name.startswith("rec_") for f in files)
    merged = list(iter_recording(base))
    assert [m.data for m in merged] == [_js(i) for i in range(300)]
    total = 0
    for f in files:
        md = read_metadata(f)
        assert md["software"] == {"version": "0.1.0"} and "recording_split" in md
        assert read_attachments(f)["config.toml"] == ("application/toml", b"[run]\n")
        n = len(list(iter_recording([f])))
        assert md[STATS_METADATA_NAME]["js.written"] == str(n)
        total += n
        if "split_duration_s" in split:
            ts = [m.log_time_ns for m in iter_recording([f])]
            assert ts[-1] - ts[0] < split["split_duration_s"] * 1e9
    assert total == 300
    assert recording_files(files[1]) == files   # any file of the series names the series


def test_close_adds_received_and_dropped_counts(tmp_path):
    p = tmp_path / "r.mcap"
    w = McapRecordWriter(p, McapWriterOptions(min_free_disk_mb=1))
    w.write("js", JS, "protobuf", codec.schema_for(JS), _js(0), 1)
    w.close(extra_counts={"received": {"js": 3}, "dropped": {"js": 2}})
    stats = read_metadata(p)[STATS_METADATA_NAME]
    assert stats["js.received"] == "3" and stats["js.dropped"] == "2" and stats["js.written"] == "1"
    with pytest.raises(RecorderError, match="closed"):
        w.write("js", JS, "protobuf", codec.schema_for(JS), _js(1), 2)


def test_disk_nearly_full_stops_with_a_clear_message(tmp_path, monkeypatch):
    p = tmp_path / "r.mcap"
    w = McapRecordWriter(p, McapWriterOptions(min_free_disk_mb=1, flush_interval_s=0.001))
    w.write("js", JS, "protobuf", codec.schema_for(JS), _js(0), 1)
    Usage = namedtuple("Usage", "total used free")
    monkeypatch.setattr(shutil, "disk_usage", lambda path: Usage(10**9, 10**9 - 1000, 1000))
    with pytest.raises(DiskNearlyFullError, match=r"only 0 MB free .*finalized"):
        w.flush()
    monkeypatch.undo()
    assert [m.data for m in iter_recording(p)] == [_js(0)]   # finalized, readable
    monkeypatch.setattr(shutil, "disk_usage", lambda path: Usage(10**9, 10**9 - 1000, 1000))
    with pytest.raises(DiskNearlyFullError, match="refused"):
        McapRecordWriter(tmp_path / "r2.mcap", McapWriterOptions(min_free_disk_mb=1))


def test_options_are_validated():
    with pytest.raises(ValueError, match="compression: must be one of"):
        McapWriterOptions(compression="gzip")
    with pytest.raises(ValueError, match="flush_interval_s"):
        McapWriterOptions(flush_interval_s=0)
    with pytest.raises(ValueError, match="jpeg_quality"):
        McapWriterOptions(jpeg_quality=101)
    with pytest.raises(RecorderError, match="does not exist"):
        McapRecordWriter("/nonexistent/dir/r.mcap")


def test_jpeg_option_reencodes_rgb_images_and_replay_restores_them(tmp_path):
    from recorder.jpeg_reencode import restore_raw_images
    rng = np.random.default_rng(1)
    frame = np.zeros((120, 160, 3), np.uint8)
    frame[:, :80] = (200, 30, 30)
    frame[:, 80:] = (20, 40, 220)
    frame = np.clip(frame.astype(int) + rng.integers(-3, 4, frame.shape), 0, 255).astype(np.uint8)
    raw = RawImage(width=160, height=120, encoding="rgb8", step=480, frame_id="left", data=frame.tobytes())
    raw.timestamp.FromNanoseconds(5)
    stereo = StereoCapture(capture_id="c1")
    stereo.left.CopyFrom(raw)
    stereo.right.CopyFrom(raw)
    p = tmp_path / "j.mcap"
    with McapRecordWriter(p, McapWriterOptions(min_free_disk_mb=1, jpeg_quality=90)) as w:
        w.write("img", "foxglove.RawImage", "protobuf", codec.schema_for("foxglove.RawImage"),
                raw.SerializeToString(), 10)
        w.write("st", "blightscout.StereoCapture", "protobuf", codec.schema_for("blightscout.StereoCapture"),
                stereo.SerializeToString(), 11)
        w.write("js", JS, "protobuf", codec.schema_for(JS), _js(1), 12)
    assert w.stats.jpeg_reencoded == 2
    img, st, js = list(iter_recording(p))
    assert img.schema_name == "foxglove.CompressedImage" and js.data == _js(1)
    assert len(img.data) < len(raw.SerializeToString()) / 3
    st_msg = StereoCapture.FromString(st.data)
    assert st.schema_name == "blightscout.StereoCapture" and st_msg.left.encoding == "jpeg"
    for rec in (img, st):
        name, _, data = restore_raw_images(rec.schema_name, rec.schema_data, rec.data)
        back = RawImage.FromString(data) if name == "foxglove.RawImage" else StereoCapture.FromString(data).left
        assert back.encoding == "rgb8" and (back.width, back.height) == (160, 120)
        err = np.abs(np.frombuffer(back.data, np.uint8).reshape(120, 160, 3).astype(int) - frame).mean()
        assert err < 4.0, f"JPEG q90 round trip too lossy: mean abs error {err}"


def test_info_on_a_known_file(tmp_path, capsys):
    p = tmp_path / "known.mcap"
    with McapRecordWriter(p, McapWriterOptions(min_free_disk_mb=1, chunk_size_bytes=4096)) as w:
        t = 1_000_000_000
        for i in range(101):                      # 100 Hz for 1 s, with a 0.8 s hole after i == 50
            ts = t + i * 10_000_000 + (800_000_000 if i > 50 else 0)
            w.write("js", JS, "protobuf", codec.schema_for(JS), _js(i), ts)
        for i in range(11):                       # 10 Hz images (schema foxglove.RawImage)
            w.write("img", "foxglove.RawImage", "protobuf", codec.schema_for("foxglove.RawImage"),
                    RawImage(width=2, height=1, encoding="mono8", step=2, data=b"ab").SerializeToString(),
                    t + i * 100_000_000)
    info = recording_info(p)
    assert info.message_count == 112 and set(info.topics) == {"js", "img"}
    js, img = info.topics["js"], info.topics["img"]
    assert js.count == 101 and js.schema_name == JS and js.schema_encoding == "protobuf"
    assert js.median_period_s == pytest.approx(0.01)
    assert len(js.gaps) == 1 and js.gaps[0].duration_s == pytest.approx(0.81)
    assert js.max_gap_s == pytest.approx(0.81)
    assert img.count == 11 and img.rate_hz == pytest.approx(10.0) and not img.gaps
    assert info.duration_s == pytest.approx(1.8)
    text = format_info(info)
    assert "blightscout.JointState" in text and "1 gaps" in text
    assert info_main([str(p)]) == 0
    assert "duration:  1.800 s" in capsys.readouterr().out


@pytest.mark.parametrize("backend", ["foxglove", "mcap"])
def test_messages_of_unknown_type_are_stored_schemaless(tmp_path, backend):
    p = tmp_path / "u.mcap"
    with McapRecordWriter(p, McapWriterOptions(backend=backend, min_free_disk_mb=1)) as w:
        w.write("odd", "", "", b"", b"\x01\x02", 5, message_encoding="protobuf")
    (m,) = list(iter_recording(p))
    assert m.data == b"\x01\x02" and m.schema_name == "" and m.message_encoding == "protobuf"
