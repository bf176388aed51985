"""Pairing left and right camera frames into stereo captures, and captures to commanded triggers.

Pure logic, no devices or threads: the camera drivers feed it frames (from two acquisition threads, under
their own lock) and commanded triggers; it returns complete pairs. A pair is formed only when

- the two exposure timestamps are within ``max_skew_ns`` of each other (one pulse exposes both cameras),
- the partner is unique (two candidates within the skew: ambiguous, the new frame is dropped), and
- where both frames know the trigger pulse they belong to (``trigger_seq >= 0``), the pulses agree;
  a frame whose pulse agrees with a partner but whose time does not is a mismatch: both are dropped.

In triggered mode (``require_trigger``) a pair must also fall in the time window of a commanded trigger
(``trigger.stamp - trigger_early_ns <= pair.stamp <= trigger.stamp + trigger_late_ns``); the pair takes the
trigger's sequence number. Frames, pairs and triggers that wait longer than ``max_wait_ns`` are dropped and
counted: a missing or mismatched frame is never paired with the wrong partner.
"""
from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

CAMERAS = ("left", "right")


@dataclass(frozen=True, eq=False)
class CameraFrame:
    """One image of one camera.

    camera: "left" or "right"; image: HxWx3 uint8 RGB (raw, distorted); stamp_ns: exposure start on the host
    clock; frame_id: the device's frame counter (-1 unknown); trigger_seq: the trigger pulse that exposed it
    when the device knows it (fakes), else -1; exposure_us / gain_db as reported with the frame (chunk data);
    received_ns: when the host got it; extras: source-specific data (simulated ground truth, ...).
    """

    camera: str
    image: np.ndarray
    stamp_ns: int
    frame_id: int = -1
    trigger_seq: int = -1
    exposure_us: float = math.nan
    gain_db: float = math.nan
    received_ns: int = 0
    extras: Mapping = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.camera not in CAMERAS:
            raise ValueError(f"camera: must be 'left' or 'right', got {self.camera!r}")


@dataclass(frozen=True, eq=False)
class StereoPair:
    """A synchronized capture: both frames of one trigger pulse. ``seq`` is the trigger's sequence number
    (the commanded trigger's in triggered mode; the pulse's or a running count in continuous mode);
    ``trigger_stamp_ns`` the trigger time (the earlier exposure stamp when no trigger was commanded)."""

    seq: int
    trigger_stamp_ns: int
    left: CameraFrame
    right: CameraFrame

    @property
    def skew_ns(self) -> int:
        """right.stamp_ns - left.stamp_ns."""
        return self.right.stamp_ns - self.left.stamp_ns

    @property
    def stamp_ns(self) -> int:
        return min(self.left.stamp_ns, self.right.stamp_ns)

    @property
    def extras(self) -> dict:
        """Extras of both frames (left's win on a clash: simulated truth is for the left image)."""
        return {**self.right.extras, **self.left.extras}


@dataclass
class PairingOptions:
    """How frames are paired (TOML section ``[drivers.camera.pairing]``).

    max_skew_ns: largest |t_left - t_right| of two frames of the same pulse (hardware-triggered cameras
        expose within microseconds; the rest is clock mapping error).
    trigger_early_ns: how much earlier than the commanded trigger's host stamp an exposure may be stamped.
    trigger_late_ns: how much later than the trigger an exposure may be stamped (latency + clock error).
    max_wait_ns: how long an unpaired frame, an untriggered pair or an unanswered trigger waits before it is
        dropped and counted.
    """

    max_skew_ns: int = 2_000_000
    trigger_early_ns: int = 5_000_000
    trigger_late_ns: int = 150_000_000
    max_wait_ns: int = 1_000_000_000

    def __post_init__(self) -> None:
        for name in ("max_skew_ns", "trigger_early_ns", "trigger_late_ns", "max_wait_ns"):
            v = getattr(self, name)
            if v < 0:
                raise ValueError(f"{name}: must be >= 0 ns, got {v}")
        if self.max_wait_ns < self.trigger_late_ns:
            raise ValueError(f"max_wait_ns: must be >= trigger_late_ns ({self.trigger_late_ns}), got {self.max_wait_ns}")


@dataclass
class PairingStats:
    """Counters since construction.

    frames: frames received per camera; dropped: frames discarded without a partner per camera (expired,
    ambiguous or mismatched); frame_id_gaps: frames the device counted but never delivered, per camera;
    pairs: pairs returned; mismatched: pairings refused because pulse and time disagree or two partners
    fit; untriggered_pairs: complete pairs no commanded trigger explains (triggered mode); missed_triggers:
    commanded triggers that got no complete pair.
    """

    frames: dict = field(default_factory=lambda: {"left": 0, "right": 0})
    dropped: dict = field(default_factory=lambda: {"left": 0, "right": 0})
    frame_id_gaps: dict = field(default_factory=lambda: {"left": 0, "right": 0})
    pairs: int = 0
    mismatched: int = 0
    untriggered_pairs: int = 0
    missed_triggers: int = 0

    def device_drops(self, camera: str) -> int:
        """Frames of ``camera`` lost for any reason (discarded here + never delivered by the device)."""
        return self.dropped[camera] + self.frame_id_gaps[camera]


@dataclass
class _Trigger:
    seq: int
    stamp_ns: int


class StereoPairer:
    """Pairs frames as described in the module docstring. Not thread-safe: call under one lock."""

    def __init__(self, options: PairingOptions | None = None, require_trigger: bool = True):
        self.options = options or PairingOptions()
        self.require_trigger = require_trigger
        self.stats = PairingStats()
        self._pending: dict[str, deque[CameraFrame]] = {"left": deque(), "right": deque()}
        self._pairs: deque[tuple[CameraFrame, CameraFrame]] = deque()
        self._triggers: deque[_Trigger] = deque()
        self._last_frame_id: dict[str, int] = {"left": -1, "right": -1}
        self._count = 0

    # ---------------------------------------------------------------- inputs
    def add_trigger(self, seq: int, stamp_ns: int) -> list[StereoPair]:
        """A trigger was commanded (its estimated pulse time on the host clock). Returns pairs it completes."""
        self._triggers.append(_Trigger(int(seq), int(stamp_ns)))
        out: list[StereoPair] = []
        still: deque = deque()
        for lf, rf in self._pairs:
            p = self._assign(lf, rf)
            if p is None:
                still.append((lf, rf))
            else:
                out.append(p)
        self._pairs = still
        return out

    def add_frame(self, frame: CameraFrame) -> list[StereoPair]:
        """A frame arrived. Returns the pairs it completes (zero or one)."""
        cam = frame.camera
        other = "right" if cam == "left" else "left"
        st = self.stats
        st.frames[cam] += 1
        last = self._last_frame_id[cam]
        if frame.frame_id >= 0:
            if last >= 0 and frame.frame_id > last + 1:
                st.frame_id_gaps[cam] += frame.frame_id - last - 1
            self._last_frame_id[cam] = max(last, frame.frame_id)

        skew = self.options.max_skew_ns
        candidates: list[CameraFrame] = []
        conflicts: list[CameraFrame] = []
        for g in self._pending[other]:
            close = abs(g.stamp_ns - frame.stamp_ns) <= skew
            both_known = g.trigger_seq >= 0 and frame.trigger_seq >= 0
            if both_known and g.trigger_seq == frame.trigger_seq and not close:
                conflicts.append(g)            # same pulse, different time: one of the two is wrong
            elif close and (not both_known or g.trigger_seq == frame.trigger_seq):
                candidates.append(g)
        if conflicts:
            st.mismatched += 1
            for g in conflicts:
                self._pending[other].remove(g)
                st.dropped[other] += 1
            st.dropped[cam] += 1
            return []
        if len(candidates) > 1:
            st.mismatched += 1
            st.dropped[cam] += 1
            return []
        if not candidates:
            self._pending[cam].append(frame)
            return []
        partner = candidates[0]
        self._pending[other].remove(partner)
        lf, rf = (frame, partner) if cam == "left" else (partner, frame)
        # Frames of this camera older than the pair were skipped by the partner camera: they cannot pair any more.
        self._drop_older(lf, rf)
        p = self._assign(lf, rf)
        if p is None:
            self._pairs.append((lf, rf))
            return []
        return [p]

    def expire(self, now_ns: int) -> None:
        """Drop (and count) frames, pairs and triggers older than ``max_wait_ns`` at ``now_ns``."""
        limit = now_ns - self.options.max_wait_ns
        st = self.stats
        for cam in CAMERAS:
            q = self._pending[cam]
            while q and q[0].stamp_ns < limit:
                q.popleft()
                st.dropped[cam] += 1
        while self._pairs and min(self._pairs[0][0].stamp_ns, self._pairs[0][1].stamp_ns) < limit:
            self._pairs.popleft()
            st.untriggered_pairs += 1
        tlimit = now_ns - max(self.options.max_wait_ns, self.options.trigger_late_ns)
        while self._triggers and self._triggers[0].stamp_ns < tlimit:
            self._triggers.popleft()
            st.missed_triggers += 1

    def reset(self) -> None:
        """Forget everything pending (on stop/start or a mode change); counters are kept."""
        for cam in CAMERAS:
            self.stats.dropped[cam] += len(self._pending[cam])
            self._pending[cam].clear()
        self.stats.untriggered_pairs += len(self._pairs)
        self._pairs.clear()
        self.stats.missed_triggers += len(self._triggers)
        self._triggers.clear()
        self._last_frame_id = {"left": -1, "right": -1}

    @property
    def pending(self) -> dict[str, int]:
        return {"left": len(self._pending["left"]), "right": len(self._pending["right"]),
                "pairs": len(self._pairs), "triggers": len(self._triggers)}

    # ---------------------------------------------------------------- internals
    def _drop_older(self, lf: CameraFrame, rf: CameraFrame) -> None:
        for cam, f in (("left", lf), ("right", rf)):
            q = self._pending[cam]
            while q and q[0].stamp_ns < f.stamp_ns - self.options.max_skew_ns:
                q.popleft()
                self.stats.dropped[cam] += 1

    def _assign(self, lf: CameraFrame, rf: CameraFrame) -> StereoPair | None:
        t = min(lf.stamp_ns, rf.stamp_ns)
        o = self.options
        match = None
        for trig in self._triggers:
            if trig.stamp_ns - o.trigger_early_ns <= t <= trig.stamp_ns + o.trigger_late_ns:
                match = trig  # the latest trigger whose window holds the pair
        if match is not None:
            # Triggers before the matched one can no longer be answered (pairs arrive in pulse order).
            while self._triggers and self._triggers[0] is not match:
                self._triggers.popleft()
                self.stats.missed_triggers += 1
            self._triggers.popleft()
            self.stats.pairs += 1
            return StereoPair(match.seq, match.stamp_ns, lf, rf)
        if self.require_trigger:
            return None
        self._count += 1
        seq = lf.trigger_seq if lf.trigger_seq >= 0 else self._count
        self.stats.pairs += 1
        return StereoPair(seq, t, lf, rf)
