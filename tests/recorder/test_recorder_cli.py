"""The verb functions the CLI calls: record_main, view_main (file sink and loopback web server)."""
from __future__ import annotations

import argparse

import pytest

from recorder.config import RecorderConfig
from recorder.mcap_reader import read_attachments, read_metadata
from recorder.recorder_node import apply_record_flags, record_main


def _record_args(out, **kw):
    base = dict(output=str(out), include=[], exclude=[], compression=None, jpeg=False, split_size_mb=None,
                split_duration_s=None, duration=0.5)
    base.update(kw)
    return argparse.Namespace(**base)


def test_record_main_finalizes_with_config_and_software_metadata(tmp_path, bus_config, capsys):
    out = tmp_path / "rec.mcap"
    rc = record_main(_record_args(out), bus_config, RecorderConfig(min_free_disk_mb=1),
                     config_text="[run]\nviewpoints = 3\n")
    assert rc == 0
    md = read_metadata(out)
    assert md["software"]["python"] and md["recorder_config"]["compression"] == "zstd"
    assert md["bus"]["robot"] == "test" and "recording_stats" in md
    assert read_attachments(out)["config.toml"][1] == b"[run]\nviewpoints = 3\n"
    assert "recorded 0 messages (0 dropped)" in capsys.readouterr().out


def test_record_main_reports_a_missing_directory(tmp_path, bus_config, capsys):
    rc = record_main(_record_args(tmp_path / "no" / "rec.mcap"), bus_config, RecorderConfig(min_free_disk_mb=1))
    assert rc == 1 and "does not exist" in capsys.readouterr().out


def test_file_attachments_name_and_type_files(tmp_path):
    from recorder.mcap_writer import RecorderError
    from recorder.recorder_node import file_attachments
    (tmp_path / "left.yaml").write_text("camera_name: left\n")
    (tmp_path / "robot.urdf").write_text("<robot/>")
    att = file_attachments([tmp_path / "left.yaml", tmp_path / "robot.urdf"])
    assert att == {"left.yaml": ("application/yaml", b"camera_name: left\n"),
                   "robot.urdf": ("application/xml", b"<robot/>")}
    with pytest.raises(RecorderError, match="cannot attach"):
        file_attachments([tmp_path / "missing.yaml"])


def test_record_flags_override_the_config_section():
    cfg = apply_record_flags(RecorderConfig(exclude=["pipeline/*"]), _record_args(
        "x.mcap", include=["drivers/*"], exclude=["drivers/camera/*"], compression="lz4", jpeg=True,
        split_size_mb=100.0, split_duration_s=60.0))
    assert cfg.include == ["drivers/*"] and cfg.exclude == ["pipeline/*", "drivers/camera/*"]
    assert cfg.compression == "lz4" and cfg.jpeg_quality == 90
    w = cfg.writer_options()
    assert w.split_size_bytes == 100_000_000 and w.split_duration_s == 60.0
    with pytest.raises(ValueError, match="queue_max_mb"):
        RecorderConfig(queue_max_mb=0)
    with pytest.raises(ValueError, match="compression"):
        RecorderConfig(compression="bz2")


def test_view_main_saves_an_rrd_from_a_recording(tmp_path, capsys):
    from rerun.chunk import RrdReader

    from bus import codec, topics
    from bus.messages import JointState
    from recorder.mcap_writer import McapRecordWriter, McapWriterOptions
    from recorder.viewer import view_main
    from robot_model.urdf import build_urdf
    src = tmp_path / "run.mcap"
    with McapRecordWriter(src, McapWriterOptions(min_free_disk_mb=1),
                          attachments={"robot.urdf": ("application/xml", build_urdf().encode())}) as w:
        for i in range(10):
            w.write(topics.ARM_JOINT_STATE.key("sim"), "blightscout.JointState", "protobuf",
                    codec.schema_for("blightscout.JointState"),
                    JointState(names=[f"joint{k}" for k in range(1, 7)], position=[0.1 * i] * 6).SerializeToString(),
                    10_000_000 * (i + 1))
    rrd = tmp_path / "run.rrd"
    assert view_main(argparse.Namespace(input=str(src), save=str(rrd), web=False, duration=None)) == 0
    summary = RrdReader(str(rrd)).store().summary()
    rows = sum(int(ln.split("rows=")[1].split()[0]) for ln in summary.splitlines()
               if ln.startswith("/world/robot/arm/link6 "))
    assert rows == 3, summary      # the initial pose + arm_every_n = 5: 2 of the 10 joint states are drawn
    assert "logged 10 blightscout.JointState" in capsys.readouterr().out


def test_view_main_refuses_to_spawn_without_a_display(monkeypatch, capsys):
    from recorder.viewer import view_main
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert view_main(argparse.Namespace(input=None, save=None, web=False, duration=1.0)) == 2
    assert "no display" in capsys.readouterr().out


def test_web_viewer_server_binds_loopback_only():
    import socket
    import urllib.request

    import psutil
    import rerun as rr

    from recorder.viewer import WebViewerServer, new_recording

    def free_port():
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            return s.getsockname()[1]

    server = WebViewerServer(grpc_port=free_port(), web_port=free_port())
    try:
        listening = {(c.laddr.ip, c.laddr.port) for c in psutil.Process(server.proc.pid).net_connections()
                     if c.status == psutil.CONN_LISTEN}
        assert listening and all(ip == "127.0.0.1" for ip, _ in listening), listening
        rec = new_recording()
        rec.set_sinks(rr.GrpcSink(server.grpc_url))
        rec.log("world/p", rr.Points3D([[0, 0, 0]]))
        rec.flush()
        rec.disconnect()
        web_port = int(server.web_url.split(":")[2].split("/")[0])
        assert urllib.request.urlopen(f"http://127.0.0.1:{web_port}/", timeout=10).status == 200
    finally:
        server.close()
    assert server.proc.poll() is not None
