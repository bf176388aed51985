"""Simulated stereo cameras that expose only when the (fake) trigger board fires.

``FakeStereoCamera(board, source)`` listens to a :class:`mocks.fake_trigger_board.FakeTriggerBoard`'s pulses
(its "trigger wire"). While armed (``start()``), each pulse exposes both simulated cameras: the joint state is
sampled at the pulse time, an :class:`ImageSource` renders the pair, and each camera delivers its frame on its
own schedule (optional lag) into the same pairing machinery the real driver uses. Faults per camera: drop a
frame in transfer, miss a trigger, lag, a mis-synchronised clock, a stale repeated buffer.

A simulated camera knows which pulse exposed each frame, and the pulse of a single trigger reaches it before the
board acknowledges the trigger: so each commanded trigger is bound to its pulse (:meth:`expect_trigger`) and its
pair is matched by pulse number, however long the render takes on a busy machine (no time window to miss).

Image sources implement ``render(trigger_seq, joint_state) -> SourceFrame(left, right, extras)``: the
simulated tree renderer (``mocks/sim/camera_source.py``), frames replayed from a recording, or the
built-in :class:`PatternImageSource` (a synthetic textured test pattern carrying the pulse number).
"""
from __future__ import annotations

import dataclasses
import heapq
import itertools
import logging
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import cv2
import numpy as np

from drivers.joint_sample import JointSample
from drivers.stereo_camera import PairedStereoCamera
from drivers.stereo_pairing import CAMERAS, CameraFrame, PairingOptions
from mocks.fake_trigger_board import FakeTriggerBoard, TriggerPulse

log = logging.getLogger(__name__)


@dataclass(frozen=True, eq=False)
class SourceFrame:
    """A rendered raw stereo pair (HxWx3 uint8 RGB each) and source-specific extras (e.g. simulated
    ``instance_ids``/``instance_classes``/``depth`` for the left image)."""

    left: np.ndarray
    right: np.ndarray
    extras: dict = field(default_factory=dict)


@runtime_checkable
class ImageSource(Protocol):
    """Produces the images a simulated camera pair sees at a trigger. ``name`` says what it is (a
    simulated source says "sim"/"synthetic"/"replay" in it)."""

    name: str

    def render(self, trigger_seq: int, joint_state: JointSample | None) -> SourceFrame: ...


class PatternImageSource:
    """Synthetic textured test pattern (NOT a camera image): smooth random texture, the right image shifted
    by ``disparity_px`` (a fronto-parallel plane), the texture scrolled by the pulse number, and the pulse
    number printed as a 32-bit barcode in the top ``BAND_ROWS`` rows of both images (:meth:`decode_seq`)."""

    name = "synthetic-pattern"
    BAND_ROWS = 16
    BITS = 32

    def __init__(self, width: int = 1440, height: int = 1080, disparity_px: int = 40, seed: int = 0):
        if width < self.BITS * 4 or height < self.BAND_ROWS * 2:
            raise ValueError(f"width, height: must be at least {self.BITS * 4}x{self.BAND_ROWS * 2}, got {width}x{height}")
        if not 0 <= disparity_px < width // 2:
            raise ValueError(f"disparity_px: must be in [0, {width // 2}), got {disparity_px}")
        self.width, self.height, self.disparity_px = width, height, disparity_px
        self._scroll = 64
        rng = np.random.default_rng(seed)
        tw = width + disparity_px + self._scroll
        coarse = rng.integers(0, 256, size=(max(height // 12, 2), max(tw // 12, 2), 3), dtype=np.uint8)
        tex = cv2.resize(coarse, (tw, height), interpolation=cv2.INTER_CUBIC).astype(np.int16)
        tex += rng.integers(-24, 25, size=tex.shape, dtype=np.int16)  # fine grain for stereo matching
        self._texture = np.clip(tex, 0, 255).astype(np.uint8)
        self._bit_w = width // self.BITS

    def _band(self, img: np.ndarray, seq: int) -> None:
        band = img[: self.BAND_ROWS]
        band[:] = 0
        for b in range(self.BITS):
            if (seq >> b) & 1:
                band[:, b * self._bit_w:(b + 1) * self._bit_w] = 255

    def render(self, trigger_seq: int, joint_state: JointSample | None) -> SourceFrame:
        o = int(trigger_seq) % self._scroll
        d = self.disparity_px
        left = np.ascontiguousarray(self._texture[:, o:o + self.width])
        right = np.ascontiguousarray(self._texture[:, o + d:o + d + self.width])
        self._band(left, trigger_seq)
        self._band(right, trigger_seq)
        extras = {"pattern_seq": int(trigger_seq)}
        if joint_state is not None:
            extras["joint_position"] = tuple(float(x) for x in joint_state.position)
        return SourceFrame(left, right, extras)

    @classmethod
    def decode_seq(cls, img: np.ndarray) -> int:
        """The pulse number printed in an image's top band (inverse of render)."""
        w = img.shape[1] // cls.BITS
        row = img[cls.BAND_ROWS // 2, :, 0] if img.ndim == 3 else img[cls.BAND_ROWS // 2]
        return sum(1 << b for b in range(cls.BITS) if row[b * w + w // 2] > 127)


@dataclass
class _CameraFaults:
    drop: int = 0          # next N exposures lost in transfer (the frame counter advances)
    miss: int = 0          # next N triggers not seen (no exposure)
    stale: int = 0         # next N deliveries repeat the previous buffer instead of the new one
    lag_s: float = 0.0     # delivery delay
    stamp_offset_ns: int = 0  # clock error of this camera's timestamps


class FakeStereoCamera(PairedStereoCamera):
    """Simulated hardware-triggered stereo pair on a :class:`FakeTriggerBoard` (the real pairing logic).

    joint_state_fn(stamp_ns) -> JointSample | None gives the arm's state at a pulse (for the image source). When
        it has none at the pulse (on a busy machine the arm's 100 Hz state samples reach the history late), the
        render thread asks again for up to `joint_state_wait_s` as they come in; the image is rendered only from
        the state at its pulse (never a newer or older one), else the pulse is lost and the capture retried.
    exposure_latency_ns: from the trigger edge to the exposure start stamped on the frame.
    """

    simulated = True

    def __init__(self, board: FakeTriggerBoard, source: ImageSource,
                 joint_state_fn: Callable[[int], JointSample | None] | None = None,
                 exposure_us: float = 100.0, gain_db: float = 0.0, exposure_latency_ns: int = 20_000,
                 pairing: PairingOptions | None = None, queue_size: int = 8,
                 clock_ns: Callable[[], int] = time.time_ns, joint_state_wait_s: float = 5.0):
        super().__init__(pairing, queue_size, clock_ns)
        self.joint_state_wait_s = float(joint_state_wait_s)
        self.board = board
        self.image_source = source
        self.source = f"fake:{source.name}"
        self.joint_state_fn = joint_state_fn
        self._exposure_us = float(exposure_us)
        self._gain_db = float(gain_db)
        self.exposure_latency_ns = int(exposure_latency_ns)
        self._faults = {c: _CameraFaults() for c in CAMERAS}
        self._fault_lock = threading.Lock()
        self._armed = False
        self._render_q: queue.Queue = queue.Queue(maxsize=4)
        self._heap: list = []
        self._heap_cond = threading.Condition()
        self._tie = itertools.count()
        self._threads: list[threading.Thread] = []
        self._stop_evt = threading.Event()
        self._frame_id = {c: 0 for c in CAMERAS}
        self._previous: dict[str, CameraFrame | None] = {c: None for c in CAMERAS}
        # single-trigger pulses seen since the last commanded trigger was bound: (seq, rendering queued)
        self._unbound: list[tuple[int, bool]] = []
        self._lost_pulses: dict[int, str] = {}   # pulse -> why, lost before its trigger was bound (_cond)
        self._pulse_lock = threading.Lock()
        self.fake_counts = {"exposures_left": 0, "exposures_right": 0, "busy_skips": 0,
                            "dropped_injected": 0, "missed_injected": 0, "stale_injected": 0}

    @property
    def exposure_us(self) -> float:
        return self._exposure_us

    @property
    def gain_db(self) -> float:
        return self._gain_db

    # ---------------------------------------------------------------- fault injection
    def drop_next(self, camera: str, n: int = 1) -> None:
        """The next ``n`` exposures of ``camera`` are lost in transfer (its frame counter still advances)."""
        with self._fault_lock:
            self._faults[_cam(camera)].drop += n

    def miss_next(self, camera: str, n: int = 1) -> None:
        """``camera`` does not see the next ``n`` trigger pulses (no exposure, counter unchanged)."""
        with self._fault_lock:
            self._faults[_cam(camera)].miss += n

    def stale_next(self, camera: str, n: int = 1) -> None:
        """``camera`` re-delivers its previous buffer instead of the next ``n`` new ones."""
        with self._fault_lock:
            self._faults[_cam(camera)].stale += n

    def set_lag(self, camera: str, lag_s: float) -> None:
        """Deliver ``camera``'s frames ``lag_s`` late (timestamps unchanged)."""
        with self._fault_lock:
            self._faults[_cam(camera)].lag_s = float(lag_s)

    def set_stamp_offset(self, camera: str, offset_ns: int) -> None:
        """Offset ``camera``'s timestamps (a badly synchronised camera clock)."""
        with self._fault_lock:
            self._faults[_cam(camera)].stamp_offset_ns = int(offset_ns)

    # ---------------------------------------------------------------- device hooks
    def _open(self) -> None:
        self._stop_evt.clear()
        self.board.add_listener(self._on_pulse)
        self._threads = [threading.Thread(target=self._render_loop, name="fake-cam-render", daemon=True),
                         threading.Thread(target=self._delivery_loop, name="fake-cam-deliver", daemon=True)]
        for t in self._threads:
            t.start()

    def _close(self) -> None:
        try:
            self.board.remove_listener(self._on_pulse)
        except ValueError:
            pass
        self._stop_evt.set()
        with self._heap_cond:
            self._heap_cond.notify_all()
        for t in self._threads:
            t.join(timeout=2.0)
        self._threads = []

    def _start_devices(self) -> None:
        for c in CAMERAS:
            self._stamp_source[c] = "simulated-trigger"
        self._armed = True

    def _stop_devices(self) -> None:
        self._armed = False

    # ---------------------------------------------------------------- simulation
    def expect_trigger(self, seq: int, stamp_ns: int) -> None:
        """A commanded trigger: bound to the newest single pulse seen since the last one (the board fires
        before it acknowledges, so its pulse is already here), so its pair is matched by pulse number. With
        no such pulse (the cameras were not armed, or busy), or a pulse already known lost, it is reported lost
        at once, with the reason (take_lost)."""
        with self._pulse_lock:
            pulses, self._unbound = self._unbound, []
        with self._cond:
            if not pulses:
                why = "no trigger pulse reached the simulated cameras (not armed)"
            elif not pulses[-1][1]:
                why = f"the simulated cameras were busy at pulse {pulses[-1][0]} (render queue full)"
            else:
                why = self._lost_pulses.pop(pulses[-1][0], "")
            if why:
                self._pairer.report_lost(seq, why)
            else:
                self._enqueue(self._pairer.add_trigger(seq, stamp_ns, pulse_seq=pulses[-1][0]))

    def _on_pulse(self, pulse: TriggerPulse) -> None:
        # Runs on the board's thread: sample the arm now (the trigger instant), render elsewhere.
        if not self._armed:
            return
        js = self.joint_state_fn(pulse.stamp_ns) if self.joint_state_fn is not None else None
        try:
            self._render_q.put_nowait((pulse, js))
            queued = True
        except queue.Full:
            self.fake_counts["busy_skips"] += 1  # cameras still reading out: the trigger is ignored
            queued = False
        if not pulse.continuous:
            with self._pulse_lock:
                self._unbound = (self._unbound + [(pulse.seq, queued)])[-8:]

    def _late_joint_state(self, stamp_ns: int) -> JointSample | None:
        """The arm's state at a pulse that had none when it fired: asked again every 10 ms for up to
        joint_state_wait_s (the samples around the pulse arrive late on a busy machine); None if still none."""
        assert self.joint_state_fn is not None
        end = time.monotonic() + self.joint_state_wait_s
        while True:
            js = self.joint_state_fn(stamp_ns)
            if js is not None or time.monotonic() >= end or self._stop_evt.wait(0.01):
                return js

    def _render_loop(self) -> None:
        while not self._stop_evt.is_set():
            try:
                pulse, js = self._render_q.get(timeout=0.05)
            except queue.Empty:
                continue
            if js is None and self.joint_state_fn is not None:
                js = self._late_joint_state(pulse.stamp_ns)
            try:
                sf = self.image_source.render(pulse.seq, js)
            except Exception as e:  # noqa: BLE001 - a failing source loses this exposure, visibly
                log.exception("fake cameras: image source %s failed for pulse %d", self.image_source.name, pulse.seq)
                self._pulse_lost(pulse.seq, f"the image source {self.image_source.name} failed: {e}")
                continue
            now_ns = self._clock_ns()
            lost: list[str] = []
            for cam, img in (("left", sf.left), ("right", sf.right)):
                with self._fault_lock:
                    f = self._faults[cam]
                    if f.miss > 0:
                        f.miss -= 1
                        self.fake_counts["missed_injected"] += 1
                        lost.append(f"the simulated {cam} camera missed pulse {pulse.seq} (injected fault)")
                        continue
                    self._frame_id[cam] += 1
                    self.fake_counts[f"exposures_{cam}"] += 1
                    if f.drop > 0:
                        f.drop -= 1
                        self.fake_counts["dropped_injected"] += 1
                        lost.append(f"the simulated {cam} camera lost its frame of pulse {pulse.seq} in transfer "
                                    "(injected fault)")
                        continue
                    stale = f.stale > 0 and self._previous[cam] is not None
                    if stale:
                        f.stale -= 1
                        self.fake_counts["stale_injected"] += 1
                        lost.append(f"the simulated {cam} camera repeated an old buffer at pulse {pulse.seq} "
                                    "(injected fault)")
                    lag, offset = f.lag_s, f.stamp_offset_ns
                if stale:
                    frame = self._previous[cam]
                else:
                    frame = CameraFrame(
                        camera=cam, image=img, stamp_ns=pulse.stamp_ns + self.exposure_latency_ns + offset,
                        frame_id=self._frame_id[cam], trigger_seq=pulse.seq, exposure_us=self._exposure_us,
                        gain_db=self._gain_db, extras=sf.extras if cam == "left" else {})
                    self._previous[cam] = frame
                due = now_ns + int(lag * 1e9)
                with self._heap_cond:
                    heapq.heappush(self._heap, (due, next(self._tie), frame))
                    self._heap_cond.notify()
            if lost:
                self._pulse_lost(pulse.seq, "; ".join(lost))

    def _pulse_lost(self, pulse_seq: int, why: str) -> None:
        """This pulse will never give a pair: its commanded trigger hears so at once (or when it is bound)."""
        with self._cond:
            if not self._pairer.lose_pulse(pulse_seq, why):
                self._lost_pulses[pulse_seq] = why
                while len(self._lost_pulses) > 8:
                    self._lost_pulses.pop(next(iter(self._lost_pulses)))

    def _delivery_loop(self) -> None:
        while not self._stop_evt.is_set():
            with self._heap_cond:
                if not self._heap:
                    self._heap_cond.wait(0.05)
                    continue
                due = self._heap[0][0]
                wait = (due - self._clock_ns()) / 1e9
                if wait > 0:
                    self._heap_cond.wait(min(wait, 0.05))
                    continue
                _, _, frame = heapq.heappop(self._heap)
            self._deliver(dataclasses.replace(frame, received_ns=self._clock_ns()))


def _cam(camera: str) -> str:
    if camera not in CAMERAS:
        raise ValueError(f"camera: must be 'left' or 'right', got {camera!r}")
    return camera
