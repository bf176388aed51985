"""Stereo captures read back from a recording: the pairing messages joined with their per-camera images.

A recording holds each capture as `camera/left/image_raw` + `camera/right/image_raw` (foxglove.RawImage, or
foxglove.CompressedImage when the recorder re-encoded them as JPEG) and the pixel-less `camera/stereo`
pairing; older recordings hold one StereoCapture with the pixels inline. `recorded_captures` yields complete
StereoCaptures either way, with rgb8 images (JPEG decoded back unless `restore_raw=False`).
"""
from __future__ import annotations

from collections.abc import Iterable, Iterator

from bus import messages as m
from bus.stereo import IMAGE_TYPES, STEREO_TYPE, StereoAssembler, image_stamp_ns
from recorder.jpeg_reencode import restore_raw_images
from recorder.mcap_reader import RecordedMessage, iter_recording

CAPTURE_SCHEMAS = (STEREO_TYPE, *IMAGE_TYPES)


def decode_capture_part(rec: RecordedMessage, restore_raw: bool = True):
    """(type name, message) of a recorded pairing or camera image, JPEG restored to rgb8 when asked."""
    name, data = rec.schema_name, rec.data
    if restore_raw:
        restored = restore_raw_images(rec.schema_name, rec.schema_data, rec.data)
        if restored is not None:
            name, _, data = restored
    cls = {STEREO_TYPE: m.StereoCapture, "foxglove.RawImage": m.RawImage,
           "foxglove.CompressedImage": m.CompressedImage}[name]
    return name, cls.FromString(data)


def recorded_captures(messages: Iterable[RecordedMessage], restore_raw: bool = True,
                      max_pending: int = 64) -> Iterator[m.StereoCapture]:
    """Every complete stereo capture among recorded messages (in their order; other schemas are skipped)."""
    asm = StereoAssembler(max_pending)
    for rec in messages:
        if rec.schema_encoding != "protobuf" or rec.schema_name not in CAPTURE_SCHEMAS:
            continue
        full = asm.add(*decode_capture_part(rec, restore_raw))
        if full is not None:
            yield full


def capture_images(files, pairing: RecordedMessage, window_ns: int = 2_000_000_000) -> list[RecordedMessage]:
    """The recorded left and right image messages of a pairing message (same trigger stamp and frame ids),
    searched within `window_ns` of its log time in `files` (exact recording files)."""
    cap = m.StereoCapture.FromString(pairing.data)
    want = {cap.left_frame_id, cap.right_frame_id}
    found: dict[str, RecordedMessage] = {}
    for rec in iter_recording(files, start_ns=max(0, pairing.log_time_ns - window_ns),
                              end_ns=pairing.log_time_ns + window_ns):
        if rec.schema_encoding != "protobuf" or rec.schema_name not in IMAGE_TYPES:
            continue
        _, img = decode_capture_part(rec, restore_raw=False)
        if img.frame_id in want and image_stamp_ns(img) == cap.trigger_stamp_ns:
            found.setdefault(img.frame_id, rec)
    return [found[f] for f in (cap.left_frame_id, cap.right_frame_id) if f in found]
