"""benchmarks/ros2.py's arithmetic (no sessions, no timing): rates from first send to last delivery, sequence
gaps, and throughput ratios as medians of per-repetition ratios against the right face."""
from __future__ import annotations

from benchmarks.ros2 import ALONE, BESIDE, ROS, ROS_ALONE, Leg, leg, ratio, table_rows

S = 1_000_000_000


def test_leg_rate_latency_and_gaps():
    t0 = 10 * S
    recs = [(t0 + 2 * S, t0, 3), (t0 + S // 2, t0, 1), (t0 + S, t0, 2), (t0 + 2 * S, t0 + S, 5)]
    g = leg(recs, 6, t0)
    assert (g.sent, g.delivered, g.rate) == (6, 4, 2.0)          # 4 delivered in the 2 s since the first send
    assert sorted(g.latency_ms) == [500.0, 1000.0, 1000.0, 2000.0]
    assert g.missing == 1 and not g.reordered                   # 4 absent; records are put in receive order
    assert leg([], 5, t0) == Leg(5, 0, 0.0, [])
    assert leg([(t0 + S, t0, 0)], 1, t0).missing is None        # no sequence numbers: no gap count


def test_ratios_pair_each_repetition_with_its_own_baseline():
    def runs(*rates):
        return [Leg(10, 10, r, [1.0]) for r in rates]
    legs = {ALONE: runs(100, 50, 80), BESIDE: runs(60, 30, 40), ROS: runs(57, 30, 20)}
    assert ratio(legs, ROS, BESIDE) == 0.95                      # median of 0.95, 1.0, 0.5
    assert ratio(legs, ROS, ALONE) == 0.57                       # median of 0.57, 0.6, 0.25
    assert ratio({ALONE: runs(0)}, ROS, ALONE) is None
    rows = table_rows({"images": legs})
    assert [r[1] for r in rows] == [ALONE, BESIDE, ROS]
    assert rows[2][2:4] == ["30/30", "30.0"] and rows[2][6:8] == ["0.95", "0.57"]
    assert rows[0][6:8] == ["-", "1.00"] and rows[1][6] == "1.00"


def test_each_face_alone_is_paired_with_our_bus_alone():
    def runs(*rates):
        return [Leg(10, 10, r, [1.0]) for r in rates]
    legs = {ALONE: runs(100, 50), ROS_ALONE: runs(90, 40), BESIDE: runs(60, 30), ROS: runs(57, 30)}
    assert abs(ratio(legs, ROS_ALONE, ALONE) - 0.85) < 1e-12     # median of 0.9, 0.8
    rows = table_rows({"images": legs})
    assert [r[1] for r in rows] == [ALONE, ROS_ALONE, BESIDE, ROS]
    assert rows[1][6:8] == ["-", "0.85"]                         # no reader of ours beside it: no "beside" ratio


def test_cpu_per_message_is_the_median_over_repetitions_and_absent_when_not_measured():
    legs = {ALONE: [Leg(10, 10, 5.0, [1.0], sender_ms=s, process_ms=p, reader_ms=r)
                    for s, p, r in ((0.7, 0.8, 0.9), (0.5, 0.6, None), (0.9, 1.0, 0.7))],
            ROS_ALONE: [Leg(10, 10, 4.0, [1.0])]}
    rows = table_rows({"images": legs})
    assert rows[0][9:] == ["0.700", "0.800", "0.800"]           # the reader's median of the two it has
    assert rows[1][9:] == ["-", "-", "-"]
