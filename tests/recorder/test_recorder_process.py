"""The recorder node as its own (spawned) process: SIGTERM finalizes the file; SIGKILL leaves a salvageable one."""
from __future__ import annotations

import os
import signal
import time

from bus import topics
from bus.messages import JointState
from bus.node import Node, spawn_process
from recorder.mcap_reader import iter_recording, read_metadata
from recorder.recover import recover


def _publish_until_recorded(node: Node, path, n_after: int, deadline_s: float = 60.0) -> int:
    """Publish joint states until the recorder process has flushed some to disk, then n_after more."""
    pub = node.publisher(topics.ARM_JOINT_STATE)
    t0 = time.time()
    seq = 0
    while not (path.exists() and path.stat().st_size > 2000):
        assert time.time() - t0 < deadline_s, "the recorder process never wrote"
        pub.put(JointState(seq=seq, position=[0.0] * 6))
        seq += 1
        time.sleep(0.01)
    for _ in range(n_after):
        pub.put(JointState(seq=seq, position=[0.0] * 6))
        seq += 1
        time.sleep(0.002)
    return seq


def test_sigterm_finalizes_and_sigkill_is_salvageable(tmp_path, bus_config):
    cfg = {"min_free_disk_mb": 1, "flush_interval_s": 0.2}
    hub = Node("hub", bus_config, role="hub")
    try:
        # 1. SIGTERM: the node stops, drains its queue and finalizes the file
        path = tmp_path / "term.mcap"
        proc = spawn_process("recorder.recorder_node:make_recorder", str(path), bus_config.hub, "test", cfg)
        sent = _publish_until_recorded(hub, path, 50)
        time.sleep(0.5)
        proc.terminate()
        proc.join(timeout=30)
        assert proc.exitcode == 0
        seqs = [JointState.FromString(m.data).seq for m in iter_recording(path)]
        assert seqs and seqs == sorted(seqs) and seqs[-1] == sent - 1
        stats = read_metadata(path)["recording_stats"]
        key = topics.ARM_JOINT_STATE.key("test")
        assert stats[f"{key}.written"] == str(len(seqs)) and stats[f"{key}.dropped"] == "0"
        assert "git_commit" in read_metadata(path)["software"] or "python" in read_metadata(path)["software"]

        # 2. SIGKILL: no footer, but recover() gets back everything flushed
        path2 = tmp_path / "kill.mcap"
        proc = spawn_process("recorder.recorder_node:make_recorder", str(path2), bus_config.hub, "test", cfg)
        _publish_until_recorded(hub, path2, 100)
        time.sleep(0.6)   # > flush_interval_s: what was sent is on disk
        os.kill(proc.pid, signal.SIGKILL)
        proc.join(timeout=10)
        rep = recover(path2, tmp_path / "kill_recovered.mcap")
        assert not rep.had_footer and rep.total_messages > 100
        got = [JointState.FromString(m.data).seq for m in iter_recording(tmp_path / "kill_recovered.mcap")]
        assert got == list(range(got[0], got[0] + len(got)))   # no hole in what came back
    finally:
        hub.close()
