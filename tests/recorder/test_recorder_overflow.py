"""Recorder queue overflow: when the writer cannot keep up, new messages are dropped, counted per topic, and
reported (status counters, the file's recording_stats metadata); what was queued is still written.

Over real Zenoh sessions on loopback. The writer is made to stall (its first write waits on an event) so the
overflow does not depend on how fast this machine is.
"""
from __future__ import annotations

import threading
import time

from bus import topics
from bus.messages import JointState
from bus.node import Node
from recorder.config import RecorderConfig
from recorder.mcap_reader import iter_recording, read_metadata
from recorder.recorder_node import RecorderNode

N = 40
PAYLOAD_BYTES = 500  # at least: a JointState with 64 positions


def _wait(cond, timeout=20.0, what="condition"):
    deadline = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.02)


def test_a_full_queue_drops_counts_and_reports(tmp_path, bus_config):
    path = tmp_path / "over.mcap"
    queue_bytes = 4 * PAYLOAD_BYTES + 100  # room for about four messages
    rec = RecorderNode(path, bus_config, RecorderConfig(min_free_disk_mb=1, queue_max_mb=queue_bytes / 1e6,
                                                        status_period_s=0.2), role="hub")
    t = rec.run_in_thread()
    assert rec.ready.wait(10), "recorder did not start"
    key = topics.ARM_JOINT_STATE.key("test")
    src = Node("flooder", bus_config)
    status = []
    try:
        src.subscribe(topics.RECORDER_STATUS, status.append)
        pub = src.raw_publisher(key, "blightscout.JointState")  # reliable: any loss is the recorder's own
        while not rec.received[key]:  # probe until the recorder's subscription is routed
            pub.put_bytes(JointState(seq=0).SerializeToString(), "blightscout.JointState")
            time.sleep(0.02)
        _wait(lambda: rec.writer.stats.written[key] == rec.received[key], what="probes written")
        probes = rec.received[key]

        gate = threading.Event()
        real_write = rec.writer.write

        def stalled_write(*a, **kw):
            gate.wait(30)
            return real_write(*a, **kw)

        rec.writer.write = stalled_write
        payloads = [JointState(seq=i, stamp_ns=i, position=[float(i)] * 64).SerializeToString() for i in range(N)]
        assert all(len(p) >= PAYLOAD_BYTES for p in payloads)
        for p in payloads:
            pub.put_bytes(p, "blightscout.JointState")
        _wait(lambda: rec.received[key] == probes + N, what="every flood message at the recorder")
        dropped = rec.dropped[key]
        gate.set()
        _wait(lambda: rec.writer.stats.written[key] + dropped == probes + N, what="the queue written out")
        _wait(lambda: any(c.name == "dropped_total" and c.value == dropped for s in status for c in s.counters),
              what="a recorder status reporting the drops")
    finally:
        src.close()
        rec.stop()
        t.join(timeout=15)
    assert not t.is_alive()

    written = probes + N - dropped
    assert 1 <= N - dropped <= 6, f"{N - dropped} of {N} kept with a queue of about four"
    assert dropped == rec.dropped[key] and dropped >= N - 6
    # reported: status counters while running and at the end, the file's own stats metadata
    counters = rec.status_counters()
    assert (counters[f"{key}.received"], counters[f"{key}.dropped"], counters[f"{key}.written"]) == (
        probes + N, dropped, written)
    assert counters["dropped_total"] == dropped
    stats = read_metadata(path)["recording_stats"]
    assert (stats[f"{key}.received"], stats[f"{key}.dropped"], stats[f"{key}.written"]) == (
        str(probes + N), str(dropped), str(written))
    last = {c.name: c.value for c in status[-1].counters}
    assert last[f"{key}.dropped"] == dropped and last[f"{key}.received"] == probes + N
    # what was kept is in the file, in order, the first flood messages first (FIFO, new ones dropped)
    seqs = [JointState.FromString(m.data).seq for m in iter_recording(path) if m.topic == key][probes:]
    assert seqs == sorted(seqs) and len(seqs) == N - dropped and seqs[0] == 0
