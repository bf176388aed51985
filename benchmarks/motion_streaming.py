"""Adapter for `python -m benchmarks motion`: its table takes `benchmarks.motion_streaming.streaming_rows()`
rows [metric, value, unit, notes]; the measurement itself is `benchmarks/arm_streaming.py`."""
from __future__ import annotations

from benchmarks.arm_streaming import main as _main
from benchmarks.arm_streaming import metric_rows


def streaming_rows() -> list:
    """Servo-stream jitter p50/p99 at 250 Hz against the fake controller, as [metric, value, unit, notes]."""
    return metric_rows((250.0,), 2.0)


def main(argv: list[str]) -> None:
    _main(argv)
