"""`python -m benchmarks row`'s trees per hour of wall time, from the row journal's record times."""
from benchmarks.row import wall_trees_per_hour


def test_wall_trees_per_hour_from_the_journal_times():
    recs = [{"event": "segment", "time": 100.0}, {"event": "stop", "time": 101.0},
            {"event": "tree", "state": "completed", "time": 160.0}, {"event": "stop", "time": 165.0},
            {"event": "tree", "state": "stopped", "time": 220.0}, {"event": "tree", "state": "fault", "time": 300.0}]
    first, steady = wall_trees_per_hour(recs)
    assert first == 3600.0 * 2 / 120.0 and steady == 3600.0 / 60.0
    assert wall_trees_per_hour(recs[:3]) == (3600.0 / 60.0, None)
    assert wall_trees_per_hour(recs + [{"event": "segment", "time": 400.0}]) is None   # a resumed row
    assert wall_trees_per_hour(recs[:2]) is None
