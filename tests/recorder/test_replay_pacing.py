"""Replay keeps the requested pace: messages go out at their recorded spacing divided by the rate.

Measured at the replay's own publishers (the moment each message is put on the bus), over real Zenoh sessions
on loopback. A replay can be late under load, never early, so "not faster than asked" is checked tightly and
"not much slower than asked" loosely (2x plus 0.5 s: load-independent, yet a rate ignored fails it).
"""
from __future__ import annotations

import time

import pytest

from bus import codec
from bus.messages import JointState
from recorder.mcap_writer import McapRecordWriter, McapWriterOptions
from recorder.replay import ReplayNode, ReplayOptions

JS = "blightscout.JointState"
TOPIC = "blightscout/test/drivers/arm/joint_state"


def _recording(path, span_s: float, n: int):
    """n joint states evenly spread over span_s seconds of log time."""
    with McapRecordWriter(path, McapWriterOptions(min_free_disk_mb=1)) as w:
        for i in range(n):
            t_ns = 1_000_000_000 + round(i * span_s / (n - 1) * 1e9)
            w.write(TOPIC, JS, "protobuf", codec.schema_for(JS), JointState(seq=i, stamp_ns=t_ns).SerializeToString(),
                    t_ns)
    return path


class _TimedReplay(ReplayNode):
    """A ReplayNode that notes time.monotonic() as each message is put on the bus."""

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.put_times: list[float] = []

    def _publisher(self, key):
        pub = super()._publisher(key)
        times = self.put_times

        class _Noting:
            def put_bytes(self, data, type_name):
                times.append(time.monotonic())
                pub.put_bytes(data, type_name)

        return _Noting()


def _replay_span(path, bus_config, rate: float, n: int) -> float:
    player = _TimedReplay(path, bus_config, ReplayOptions(rate=rate), role="hub")   # alone on its bus
    t = player.run_in_thread()
    try:
        assert player.done.wait(60), "replay did not finish"
    finally:
        player.stop()
        t.join(timeout=10)
    assert len(player.put_times) == n and player.published[TOPIC] == n
    return player.put_times[-1] - player.put_times[0]


@pytest.mark.parametrize("rate, span_s", [(0.5, 0.8), (4.0, 4.0)])
def test_replay_keeps_the_requested_rate(tmp_path, bus_config, rate, span_s):
    n = 21
    expected = span_s / rate
    got = _replay_span(_recording(tmp_path / "r.mcap", span_s, n), bus_config, rate, n)
    assert got >= 0.95 * expected - 0.02, f"rate {rate}: {got:.3f} s, faster than the requested {expected:.3f} s"
    assert got <= 2.0 * expected + 0.5, f"rate {rate}: {got:.3f} s, far slower than the requested {expected:.3f} s"


def test_rate_zero_replays_as_fast_as_possible(tmp_path, bus_config):
    n = 21
    got = _replay_span(_recording(tmp_path / "r.mcap", 5.0, n), bus_config, 0.0, n)
    assert got < 2.5, f"rate 0 took {got:.3f} s for 5 s of recording"
