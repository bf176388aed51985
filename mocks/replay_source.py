"""REPLAYED camera images: an `ImageSource` for the fake cameras that serves a recording's stereo captures.

`ReplayImageSource(path).render(trigger_seq, joint_state) -> SourceFrame(left, right, extras)` returns the
recorded stereo pairs (raw RGB, as the cameras sent them: the `blightscout.StereoCapture` pairing joined with
its `camera/left|right/image_raw` images, or an older recording's StereoCapture with the pixels inline) so that the fake trigger board
and fake cameras drive the real capture path with real images:
- mode "sequence" (default): the n-th render returns the n-th recorded capture (wrapping when `loop`);
- mode "nearest_joint": the capture whose recorded joint state is closest (Euclidean, rad) to `joint_state`,
  for when the planner drives the arm back to the recorded viewpoints.
`extras` says it is a replay (`source`, `replayed`), names the recorded capture, carries the recorded joint
positions and, for captures that were simulated, the simulation truth (instance ids/classes, depth).

Reads the MCAP file directly with the `mcap` reader and `bus.messages` (mocks may not import `recorder`);
images are fetched on demand (indexed reads by log time), so long recordings need little memory.
"""
from __future__ import annotations

import os
import re
import threading
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from mcap.reader import make_reader

from bus.messages import CompressedImage, RawImage, StereoCapture
from bus.stereo import StereoAssembler

try:
    from mocks.fake_cameras import SourceFrame
except ImportError:  # pragma: no cover - the capture engineer's module is optional here
    from dataclasses import field

    @dataclass(frozen=True, eq=False)
    class SourceFrame:  # type: ignore[no-redef]
        left: np.ndarray
        right: np.ndarray
        extras: dict = field(default_factory=dict)

STEREO_SCHEMA = "blightscout.StereoCapture"
IMAGE_SCHEMAS = {"foxglove.RawImage": RawImage, "foxglove.CompressedImage": CompressedImage}


class ReplaySourceError(ValueError):
    """The recording cannot serve captures (names the file and what is missing)."""


@dataclass(frozen=True)
class _Entry:
    file: Path
    topic: str
    log_time_ns: int
    capture_id: str
    trigger_seq: int
    q: np.ndarray


def _image_array(img) -> np.ndarray:
    """HxWx3 RGB uint8 of a recorded foxglove.RawImage (rgb8, bgr8, mono8, or the recorder's "jpeg")."""
    if img.encoding == "jpeg":
        bgr = cv2.imdecode(np.frombuffer(img.data, np.uint8), cv2.IMREAD_COLOR)
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    ch = 1 if img.encoding == "mono8" else 3
    step = img.step or img.width * ch
    a = np.frombuffer(img.data, np.uint8)[: step * img.height].reshape(img.height, step)[:, : img.width * ch]
    if ch == 1:
        return np.repeat(a.reshape(img.height, img.width, 1), 3, axis=2)
    a = a.reshape(img.height, img.width, 3)
    return np.ascontiguousarray(a[:, :, ::-1]) if img.encoding == "bgr8" else a.copy()


def _files(path: str | os.PathLike) -> list[Path]:
    p = Path(path)
    if p.is_dir():
        return sorted(p.glob("*.mcap"))
    if p.is_file():
        return [p]
    m = re.match(r"^(.+)_\d{4}$", p.stem)
    stem = m.group(1) if m else p.stem
    return sorted(p.parent.glob(f"{stem}_[0-9][0-9][0-9][0-9]{p.suffix or '.mcap'}"))


def _joint_positions(joint_state) -> np.ndarray | None:
    if joint_state is None:
        return None
    for attr in ("position", "q", "positions"):
        if hasattr(joint_state, attr):
            joint_state = getattr(joint_state, attr)
            break
    return np.asarray(list(joint_state), dtype=np.float64).reshape(-1)


class ReplayImageSource:
    """REPLAYED stereo captures from an MCAP recording (see module docstring)."""

    def __init__(self, path: str | os.PathLike, topic: str | None = None, mode: str = "sequence",
                 loop: bool = True):
        if mode not in ("sequence", "nearest_joint"):
            raise ValueError(f"mode: must be 'sequence' or 'nearest_joint', got {mode!r}")
        self.path = Path(path)
        self.mode, self.loop = mode, loop
        self.name = f"replay:{self.path.name}"
        files = _files(path)
        if not files:
            raise ReplaySourceError(f"{path}: no such recording")
        self._entries: list[_Entry] = []
        for f in files:
            with open(f, "rb") as fh:
                reader = make_reader(fh)
                summary = reader.get_summary()
                if summary is None:
                    raise ReplaySourceError(f"{f}: not a finalized MCAP file (recover it first)")
                stereo_topics = [ch.topic for ch in summary.channels.values()
                                 if summary.schemas.get(ch.schema_id) is not None
                                 and summary.schemas[ch.schema_id].name == STEREO_SCHEMA
                                 and (topic is None or ch.topic == topic)]
                if not stereo_topics:
                    continue
                for _, ch, msg in reader.iter_messages(topics=stereo_topics):
                    cap = StereoCapture.FromString(msg.data)
                    q = np.asarray(cap.joint_state.position, np.float64) if cap.HasField("joint_state") \
                        else np.zeros(0)
                    self._entries.append(_Entry(f, ch.topic, msg.log_time, cap.capture_id, cap.trigger_seq, q))
        if not self._entries:
            raise ReplaySourceError(f"{path}: holds no {STEREO_SCHEMA} messages"
                                    + (f" on topic {topic!r}" if topic else ""))
        self._entries.sort(key=lambda e: e.log_time_ns)
        self._next = 0
        self._lock = threading.Lock()

    def __len__(self) -> int:
        return len(self._entries)

    def _pick(self, joint_state) -> int:
        if self.mode == "nearest_joint":
            q = _joint_positions(joint_state)
            if q is not None and q.size:
                d = [np.linalg.norm(e.q - q) if e.q.shape == q.shape else np.inf for e in self._entries]
                if np.isfinite(min(d)):
                    return int(np.argmin(d))
        with self._lock:
            i = self._next
            if i >= len(self._entries):
                if not self.loop:
                    raise ReplaySourceError(f"{self.path}: all {len(self._entries)} recorded captures were "
                                            f"served (loop=False)")
                i = 0
            self._next = i + 1
        return i

    def _load(self, e: _Entry) -> StereoCapture:
        """The recorded capture with its images: inline (old recordings) or from the per-camera image
        channels recorded around it (the images arrive just before their pairing message)."""
        window_ns = 2_000_000_000
        asm = StereoAssembler()
        with open(e.file, "rb") as fh:
            reader = make_reader(fh)
            summary = reader.get_summary()
            image_topics = [ch.topic for ch in summary.channels.values()
                            if summary.schemas.get(ch.schema_id) is not None
                            and summary.schemas[ch.schema_id].name in IMAGE_SCHEMAS]
            for schema, ch, msg in reader.iter_messages(topics=[e.topic, *image_topics],
                                                        starting_at=max(0, e.log_time_ns - window_ns),
                                                        ending_before=e.log_time_ns + window_ns,
                                                        log_time_order=True):
                if schema.name == STEREO_SCHEMA:
                    part = StereoCapture.FromString(msg.data)
                    if part.capture_id != e.capture_id:
                        continue
                else:
                    part = IMAGE_SCHEMAS[schema.name].FromString(msg.data)
                full = asm.add(schema.name, part)
                if full is not None and full.capture_id == e.capture_id:
                    return full
        raise ReplaySourceError(f"{e.file}: capture {e.capture_id} (log time {e.log_time_ns}) has no recorded "
                                f"left and right image (record camera/left|right/image_raw with camera/stereo)")

    def render(self, trigger_seq: int, joint_state=None) -> SourceFrame:
        """The recorded pair for this trigger (REPLAYED, not rendered); see the module docstring."""
        i = self._pick(joint_state)
        e = self._entries[i]
        cap = self._load(e)
        extras = {"source": self.name, "replayed": True, "simulated": bool(cap.simulated),
                  "recorded_capture_id": cap.capture_id, "recorded_trigger_seq": int(cap.trigger_seq),
                  "recorded_index": i, "trigger_seq": int(trigger_seq), "recorded_joint_positions": e.q}
        if cap.HasField("sim_truth") and cap.sim_truth.width:
            st = cap.sim_truth
            if st.instance_ids:
                extras["instance_ids"] = np.frombuffer(st.instance_ids, "<i4").reshape(st.height, st.width).copy()
                extras["instance_classes"] = dict(st.instance_class)
            if st.depth:
                extras["depth"] = np.frombuffer(st.depth, "<f4").reshape(st.height, st.width).copy()
        return SourceFrame(_image_array(cap.left), _image_array(cap.right), extras)
