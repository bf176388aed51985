"""Encode the camera messages (two 4.7 MB RawImages, a StereoCapture with simulated truth) in one copy.

Building the protobuf message and serializing it copies every image three times (``tobytes``, the field
assignment, ``SerializeToString``). A protobuf message's wire form is the concatenation of its fields in any
order, so the same bytes are produced by serializing the small fields normally and appending the image
fields as length-delimited records whose payload is the numpy buffer itself: ``b"".join`` copies each image
once. Any protobuf parser reads the result as the same StereoCapture (tested against the slow path).
"""
from __future__ import annotations

import numpy as np

from bus import messages as m

_WIRE_LEN = 2  # length-delimited wire type
_F_RAW_DATA = m.RawImage.DESCRIPTOR.fields_by_name["data"].number
_F_LEFT = m.StereoCapture.DESCRIPTOR.fields_by_name["left"].number
_F_RIGHT = m.StereoCapture.DESCRIPTOR.fields_by_name["right"].number
_F_TRUTH = m.StereoCapture.DESCRIPTOR.fields_by_name["sim_truth"].number
_F_IDS = m.SimTruth.DESCRIPTOR.fields_by_name["instance_ids"].number
_F_DEPTH = m.SimTruth.DESCRIPTOR.fields_by_name["depth"].number
STEREO_CAPTURE_TYPE = m.StereoCapture.DESCRIPTOR.full_name


def _varint(n: int) -> bytes:
    out = bytearray()
    while True:
        b = n & 0x7F
        n >>= 7
        if n:
            out.append(b | 0x80)
        else:
            out.append(b)
            return bytes(out)


def _nbytes(parts: list) -> int:
    return sum(memoryview(p).nbytes for p in parts)


def _field(number: int, parts: list) -> list:
    """A length-delimited field ``number`` whose payload is the concatenation of ``parts``."""
    return [_varint((number << 3) | _WIRE_LEN), _varint(_nbytes(parts)), *parts]


def _raw(a: np.ndarray) -> memoryview:
    return memoryview(np.ascontiguousarray(a)).cast("B")


def raw_image_parts(img: np.ndarray, stamp_ns: int, frame_id: str, encoding: str | None = None) -> list:
    """Wire parts of a foxglove RawImage of an HxWx3 uint8 image (rgb8) or HxW uint8 (mono8)."""
    a = np.ascontiguousarray(img, dtype=np.uint8)
    ch = a.shape[2] if a.ndim == 3 else 1
    encoding = encoding or ("mono8" if ch == 1 else "rgb8")
    hdr = m.RawImage(frame_id=frame_id, width=a.shape[1], height=a.shape[0], encoding=encoding,
                     step=a.shape[1] * ch)
    hdr.timestamp.FromNanoseconds(int(stamp_ns))
    return [hdr.SerializeToString(), *_field(_F_RAW_DATA, [_raw(a)])]


def sim_truth_parts(extras: dict) -> list | None:
    """Wire parts of SimTruth from extras ``instance_ids`` (int32 HxW), ``instance_classes``, ``depth``."""
    ids = extras.get("instance_ids")
    if ids is None:
        return None
    ids = np.ascontiguousarray(ids, dtype="<i4")
    hdr = m.SimTruth(width=ids.shape[1], height=ids.shape[0])
    for k, v in (extras.get("instance_classes") or {}).items():
        hdr.instance_class[int(k)] = int(v)
    parts = [hdr.SerializeToString(), *_field(_F_IDS, [_raw(ids)])]
    depth = extras.get("depth")
    if depth is not None:
        parts += _field(_F_DEPTH, [_raw(np.ascontiguousarray(depth, dtype="<f4"))])
    return parts


def encode_stereo_capture(base: m.StereoCapture, left: list | None = None, right: list | None = None,
                          truth: list | None = None) -> bytes:
    """Serialized StereoCapture = ``base`` (no images, no sim_truth) + optional left/right RawImage parts
    (:func:`raw_image_parts`; the drivers send none: the images travel on their own channels) + optional
    SimTruth parts."""
    if base.HasField("left") or base.HasField("right") or base.HasField("sim_truth"):
        raise ValueError("base: must not carry left/right/sim_truth (they are appended)")
    parts = [base.SerializeToString()]
    if left is not None:
        parts += _field(_F_LEFT, left)
    if right is not None:
        parts += _field(_F_RIGHT, right)
    if truth is not None:
        parts += _field(_F_TRUTH, truth)
    return b"".join(parts)


def raw_image_bytes(parts: list) -> bytes:
    """A serialized RawImage from :func:`raw_image_parts` (what camera/left|right/image_raw carry)."""
    return b"".join(parts)
