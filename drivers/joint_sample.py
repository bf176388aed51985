"""Joint states sampled at trigger time: a sample type and a short history that interpolates.

Every stereo capture carries the arm's joint state at its trigger. The camera side asks a
``joint_state_fn(stamp_ns) -> JointSample | None``; :class:`JointStateHistory` is such a function, fed from
the arm's 100 Hz state stream (or ``Arm.read_state``), interpolating linearly between the two samples around
the trigger time.
"""
from __future__ import annotations

import bisect
import threading
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True, eq=False)
class JointSample:
    """Joint positions ``position`` (rad) and velocities ``velocity`` (rad/s, may be empty) of the joints
    ``names`` at ``stamp_ns`` (host clock, integer ns)."""

    stamp_ns: int
    position: np.ndarray
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(0))
    names: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "position", np.asarray(self.position, dtype=np.float64).reshape(-1))
        object.__setattr__(self, "velocity", np.asarray(self.velocity, dtype=np.float64).reshape(-1))
        object.__setattr__(self, "names", tuple(self.names))
        if self.velocity.size not in (0, self.position.size):
            raise ValueError(f"velocity: must be empty or match position ({self.position.size}), "
                             f"got {self.velocity.size}")
        if self.names and len(self.names) != self.position.size:
            raise ValueError(f"names: must be empty or match position ({self.position.size}), got {len(self.names)}")


class JointStateHistory:
    """Thread-safe ring of recent joint samples; ``history(stamp_ns)`` interpolates the state at a time.

    capacity: samples kept (at 100 Hz, 512 = 5 s).
    max_gap_ns: refuse to interpolate across a gap longer than this (stream stalled) and to extrapolate
        more than this beyond the newest/oldest sample: returns None instead of a stale state.
    still_max_gap_ns: ... except across a gap of up to this long whose two samples show a still arm (the same
        positions within `still_tol_rad`, every velocity given within `still_speed_rps`): the arm's state at any
        time between them is that position. A busy machine starves the 100 Hz sampler for a second or more
        while the arm waits at a viewpoint for its capture; 0 turns this off.
    """

    def __init__(self, capacity: int = 512, max_gap_ns: int = 100_000_000, still_max_gap_ns: int = 2_000_000_000,
                 still_tol_rad: float = 1e-5, still_speed_rps: float = 1e-3):
        if capacity < 2:
            raise ValueError(f"capacity: must be >= 2, got {capacity}")
        if max_gap_ns <= 0:
            raise ValueError(f"max_gap_ns: must be > 0, got {max_gap_ns}")
        self.max_gap_ns = int(max_gap_ns)
        self.still_max_gap_ns = int(still_max_gap_ns)
        self.still_tol_rad, self.still_speed_rps = float(still_tol_rad), float(still_speed_rps)
        self._samples: deque[JointSample] = deque(maxlen=capacity)
        self._stamps: deque[int] = deque(maxlen=capacity)
        self._lock = threading.Lock()

    def add(self, sample: JointSample) -> None:
        """Append a sample (samples older than the newest are ignored: the stream is time ordered)."""
        with self._lock:
            if self._stamps and sample.stamp_ns < self._stamps[-1]:
                return
            self._samples.append(sample)
            self._stamps.append(sample.stamp_ns)

    def add_values(self, stamp_ns: int, position: Sequence[float], velocity: Sequence[float] = (),
                   names: Sequence[str] = ()) -> None:
        self.add(JointSample(int(stamp_ns), np.asarray(position), np.asarray(velocity), tuple(names)))

    def latest(self) -> JointSample | None:
        with self._lock:
            return self._samples[-1] if self._samples else None

    def __len__(self) -> int:
        return len(self._samples)

    def __call__(self, stamp_ns: int) -> JointSample | None:
        return self.at(stamp_ns)

    def at(self, stamp_ns: int) -> JointSample | None:
        """The joint state at ``stamp_ns``: q(t) = q0 + (q1 - q0) (t - t0) / (t1 - t0) between the bracketing
        samples; the nearest sample when t is within ``max_gap_ns`` outside the history; None otherwise."""
        with self._lock:
            if not self._samples:
                return None
            stamps = list(self._stamps)
            i = bisect.bisect_left(stamps, stamp_ns)
            if i < len(stamps) and stamps[i] == stamp_ns:
                s = self._samples[i]
                return s
            if i == 0:
                s = self._samples[0]
                return _restamp(s, stamp_ns) if s.stamp_ns - stamp_ns <= self.max_gap_ns else None
            if i == len(stamps):
                s = self._samples[-1]
                return _restamp(s, stamp_ns) if stamp_ns - s.stamp_ns <= self.max_gap_ns else None
            a, b = self._samples[i - 1], self._samples[i]
        if b.stamp_ns - a.stamp_ns > self.max_gap_ns:
            if b.stamp_ns - a.stamp_ns <= self.still_max_gap_ns and self._still(a, b):
                return _restamp(a, stamp_ns)
            return None
        w = (stamp_ns - a.stamp_ns) / (b.stamp_ns - a.stamp_ns)
        pos = a.position + w * (b.position - a.position)
        vel = a.velocity + w * (b.velocity - a.velocity) if a.velocity.size and b.velocity.size else np.zeros(0)
        return JointSample(int(stamp_ns), pos, vel, a.names)


    def _still(self, a: JointSample, b: JointSample) -> bool:
        """Both samples show the arm at rest at the same place (positions within still_tol_rad, velocities, where
        given, within still_speed_rps)."""
        if a.position.shape != b.position.shape or not np.all(np.abs(a.position - b.position) <= self.still_tol_rad):
            return False
        return all(not v.size or bool(np.all(np.abs(v) <= self.still_speed_rps)) for v in (a.velocity, b.velocity))


def _restamp(s: JointSample, stamp_ns: int) -> JointSample:
    return JointSample(int(stamp_ns), s.position, s.velocity, s.names)
