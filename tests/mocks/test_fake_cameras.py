"""Trigger -> both fake cameras -> one paired capture; drops, lags and mismatches are detected and counted.

The real SerialTriggerBoard talks to the fake microcontroller on a pty; the fake cameras expose on its pulses.
"""
from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from drivers.joint_sample import JointSample
from drivers.stereo_camera import StereoCamera
from drivers.stereo_pairing import PairingOptions
from drivers.trigger_board import SerialTriggerBoard, TriggerBoardConfig
from mocks.fake_cameras import FakeStereoCamera, ImageSource, PatternImageSource
from mocks.fake_trigger_board import FakeTriggerBoard

MS = 1_000_000
W, H = 320, 240
# Short waits so that drop tests expire orphans quickly (EXPIRE_S), with headroom for a loaded machine.
FAST_PAIRING = PairingOptions(max_skew_ns=2 * MS, trigger_early_ns=10 * MS, trigger_late_ns=250 * MS,
                              max_wait_ns=300 * MS)
EXPIRE_S = 0.35


def arm_joint_state(stamp_ns: int) -> JointSample:
    """A moving arm: joint i at 0.1*i + 1 rad/s * t (t in s, wrapped to 1000 s)."""
    t = (stamp_ns % (1000 * 10**9)) / 1e9
    return JointSample(stamp_ns, 0.1 * np.arange(6) + t, np.ones(6))


@pytest.fixture
def rig():
    with FakeTriggerBoard(rate_hz=1) as fake:
        cfg = TriggerBoardConfig(port=fake.port, timeout_s=0.5, open_settle_s=0.0, value_delay_s=0.01)
        with SerialTriggerBoard(cfg) as board, \
                FakeStereoCamera(fake, PatternImageSource(W, H, disparity_px=12), arm_joint_state,
                                 pairing=FAST_PAIRING) as cam:
            yield fake, board, cam


def capture(board, cam, timeout_s=0.5):
    ev = board.trigger()
    cam.expect_trigger(ev.seq, ev.stamp_ns)
    return ev, cam.grab(timeout_s)


def test_protocols():
    assert isinstance(PatternImageSource(W, H), ImageSource)
    with FakeTriggerBoard() as fake:
        assert isinstance(FakeStereoCamera(fake, PatternImageSource(W, H)), StereoCamera)


def test_pattern_source_is_a_consistent_stereo_pair():
    src = PatternImageSource(W, H, disparity_px=12)
    f = src.render(77, None)
    assert f.left.shape == f.right.shape == (H, W, 3) and f.left.dtype == np.uint8
    assert PatternImageSource.decode_seq(f.left) == PatternImageSource.decode_seq(f.right) == 77
    b = PatternImageSource.BAND_ROWS
    # A fronto-parallel plane at 12 px disparity: left(u) == right(u - 12) below the barcode band.
    np.testing.assert_array_equal(f.left[b:, 12:], f.right[b:, :-12])
    assert not np.array_equal(src.render(78, None).left[b:], f.left[b:])
    assert "synthetic" in src.name


def test_one_trigger_one_pair_with_joint_state_at_trigger(rig):
    fake, board, cam = rig
    cam.start(triggered=True)
    for _ in range(3):
        ev, pair = capture(board, cam)
        assert pair is not None
        pulse = fake.pulses[-1]
        assert pair.seq == ev.seq
        assert PatternImageSource.decode_seq(pair.left.image) == pulse.seq
        assert PatternImageSource.decode_seq(pair.right.image) == pulse.seq
        assert pair.left.trigger_seq == pair.right.trigger_seq == pulse.seq
        # The images were rendered from the arm's state at the pulse, not at the grab.
        np.testing.assert_allclose(pair.extras["joint_position"], arm_joint_state(pulse.stamp_ns).position)
        assert abs(pair.left.stamp_ns - pulse.stamp_ns) < 1 * MS
        assert pair.left.exposure_us == 100.0
    st = cam.stats()
    assert st.pairs == 3 and st.left.frames == st.right.frames == 3
    assert st.left.dropped == st.right.dropped == 0 and st.missed_triggers == 0


def test_pulses_ignored_while_not_armed(rig):
    fake, board, cam = rig
    ev, pair = capture(board, cam, timeout_s=0.2)
    assert pair is None and cam.stats().left.frames == 0


def test_continuous_mode_at_board_rate(rig):
    fake, board, cam = rig
    board.set_rate_hz(20)
    cam.start(triggered=False)
    board.start_continuous()
    pairs = []
    deadline = time.monotonic() + 5.0
    while len(pairs) < 6 and time.monotonic() < deadline:
        p = cam.grab(0.5)
        if p is not None:
            pairs.append(p)
    board.stop_continuous()
    assert len(pairs) == 6
    seqs = [p.seq for p in pairs]
    assert seqs == sorted(seqs) and len(set(seqs)) == 6
    for p in pairs:
        assert PatternImageSource.decode_seq(p.left.image) == PatternImageSource.decode_seq(p.right.image) == p.seq
    assert cam.stats().left.fps > 0


def test_dropped_frame_loses_that_capture_only(rig):
    fake, board, cam = rig
    cam.start(triggered=True)
    assert capture(board, cam)[1] is not None
    cam.drop_next("right")
    ev, pair = capture(board, cam, timeout_s=0.3)
    assert pair is None
    ev, pair = capture(board, cam)  # the next trigger pairs normally, never with the orphan left frame
    assert pair is not None and pair.seq == ev.seq
    assert PatternImageSource.decode_seq(pair.left.image) == PatternImageSource.decode_seq(pair.right.image)
    time.sleep(EXPIRE_S)
    cam.grab(0.0)  # let the pairer expire the orphan
    st = cam.stats()
    assert st.right.frame_id_gaps == 1 and st.right.dropped >= 1
    assert st.left.dropped == 1 and st.missed_triggers == 1 and st.pairs == 2


def test_missed_trigger_on_one_camera(rig):
    fake, board, cam = rig
    cam.start(triggered=True)
    cam.miss_next("left")
    assert capture(board, cam, timeout_s=0.3)[1] is None
    assert capture(board, cam)[1] is not None
    time.sleep(EXPIRE_S)
    cam.grab(0.0)
    st = cam.stats()
    assert st.right.dropped == 1 and st.left.dropped == 0 and st.missed_triggers == 1
    assert cam.fake_counts["missed_injected"] == 1


def test_lagging_camera_still_pairs(rig):
    fake, board, cam = rig
    cam.start(triggered=True)
    cam.set_lag("right", 0.08)
    ev, pair = capture(board, cam, timeout_s=1.0)
    assert pair is not None and pair.seq == ev.seq
    assert pair.right.received_ns - pair.right.stamp_ns >= 79 * MS  # delivered no earlier than its lag
    assert abs(pair.skew_ns) < 1 * MS


def test_desynchronised_clock_is_a_counted_mismatch(rig):
    fake, board, cam = rig
    cam.start(triggered=True)
    cam.set_stamp_offset("right", 10 * MS)
    assert capture(board, cam, timeout_s=0.3)[1] is None
    st = cam.stats()
    assert st.mismatched == 1 and st.left.dropped == 1 and st.right.dropped == 1 and st.pairs == 0


def test_stale_buffer_is_never_paired(rig):
    fake, board, cam = rig
    cam.start(triggered=True)
    assert capture(board, cam)[1] is not None
    cam.stale_next("right")
    assert capture(board, cam, timeout_s=0.3)[1] is None  # right re-delivered pulse 1's buffer
    ev, pair = capture(board, cam)
    assert pair is not None and pair.seq == ev.seq
    assert PatternImageSource.decode_seq(pair.right.image) == PatternImageSource.decode_seq(pair.left.image)
    time.sleep(EXPIRE_S)
    cam.grab(0.0)
    st = cam.stats()
    # Right: the stale buffer was discarded and the new frame it replaced never arrived (a counter gap).
    assert st.pairs == 2 and st.left.dropped == 1 and st.right.dropped == 2 and st.right.frame_id_gaps == 1


def test_queue_keeps_newest(rig):
    fake, board, cam = rig
    cam._queue_size = 2
    cam.start(triggered=False)
    for _ in range(4):
        ev = board.trigger()
        deadline = time.monotonic() + 1.0
        while cam.stats().pairs < ev.seq and time.monotonic() < deadline:
            time.sleep(0.005)
    assert cam.stats().queue_overflow == 2
    assert [cam.grab(0.1).seq, cam.grab(0.1).seq] == [3, 4]


class GatedSource(PatternImageSource):
    """The pattern, rendered only once the test opens the gate (a render slower than any pairing window)."""

    name = "synthetic-pattern-gated"

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.gate = threading.Event()
        self.started = threading.Event()

    def render(self, trigger_seq, joint_state):
        self.started.set()
        assert self.gate.wait(30), "the test never opened the gate"
        return super().render(trigger_seq, joint_state)


def test_a_render_slower_than_the_pairing_window_still_delivers_its_pair():
    """Simulated pairs are matched by pulse: a render that outlasts max_wait_ns many times over still gives the
    commanded trigger its own pair (a time window would have dropped trigger and frames)."""
    src = GatedSource(W, H, disparity_px=12)
    with FakeTriggerBoard() as fake, \
            SerialTriggerBoard(TriggerBoardConfig(port=fake.port, timeout_s=0.5, open_settle_s=0.0,
                                                  value_delay_s=0.01)) as board, \
            FakeStereoCamera(fake, src, arm_joint_state, pairing=FAST_PAIRING) as cam:
        cam.start(triggered=True)
        ev = board.trigger()
        cam.expect_trigger(ev.seq, ev.stamp_ns)
        assert src.started.wait(10)
        # wait (by the cameras' own clock) until the trigger is three pairing windows old, expiring meanwhile
        while time.time_ns() < ev.stamp_ns + 3 * FAST_PAIRING.max_wait_ns:
            assert cam.grab(0.05) is None
        src.gate.set()
        pair = cam.grab(30.0)
    assert pair is not None and pair.seq == ev.seq
    assert PatternImageSource.decode_seq(pair.left.image) == PatternImageSource.decode_seq(pair.right.image) \
        == fake.pulses[-1].seq
    assert cam.take_lost() == [] and cam.stats().missed_triggers == 0


def test_a_lost_frame_is_reported_at_once_naming_the_camera(rig):
    """An injected transfer loss is known when the pulse is rendered: the trigger is reported lost then (the
    camera service answers its request at once), not after a timeout."""
    fake, board, cam = rig
    cam.start(triggered=True)
    cam.drop_next("right")
    ev = board.trigger()
    cam.expect_trigger(ev.seq, ev.stamp_ns)
    deadline = time.monotonic() + 30
    lost = []
    while not lost and time.monotonic() < deadline:
        lost = cam.take_lost()
        time.sleep(0.01)
    assert lost and lost[0][0] == ev.seq and "simulated right camera lost its frame" in lost[0][1], lost
    assert "no trigger pulse" in _lost_reason_when_not_armed(board, cam)


def _lost_reason_when_not_armed(board, cam):
    cam.stop()
    ev = board.trigger()
    cam.expect_trigger(ev.seq, ev.stamp_ns)
    (seq, why), = cam.take_lost()
    assert seq == ev.seq
    return why


def test_a_pulse_whose_joint_samples_arrive_late_is_rendered_at_its_own_state():
    """A busy machine: the arm's samples around a pulse reach the joint history after the pulse fired. The
    render thread asks again (bounded) and gets the state interpolated AT the pulse; with no samples at all it
    gives up with None (the image source then refuses, the pulse is lost and the capture retried)."""
    from drivers.joint_sample import JointStateHistory

    history = JointStateHistory(max_gap_ns=100 * MS)
    history.add_values(1_000 * MS, np.zeros(6))
    cam = FakeStereoCamera(None, PatternImageSource(W, H), history, joint_state_wait_s=10.0)
    pulse_ns = 1_300 * MS                      # 300 ms after the newest sample: none at the pulse
    assert history(pulse_ns) is None
    late = threading.Timer(0.05, lambda: (history.add_values(1_250 * MS, np.full(6, 0.5)),
                                          history.add_values(1_350 * MS, np.full(6, 1.5))))
    late.start()
    try:
        js = cam._late_joint_state(pulse_ns)
    finally:
        late.cancel()
    assert js is not None and js.stamp_ns == pulse_ns
    np.testing.assert_allclose(js.position, np.full(6, 1.0))   # halfway between the late samples
    cam.joint_state_wait_s = 0.05
    assert cam._late_joint_state(5_000 * MS) is None           # never any sample near it: bounded, None
