"""Optional JPEG re-encoding of RGB/mono images: the ONE documented exception to "same bytes as on the bus".

Off by default (`McapWriterOptions.jpeg_quality = 0`). When on:
- a top-level `foxglove.RawImage` (rgb8, bgr8, mono8) becomes a `foxglove.CompressedImage` (format "jpeg",
  same timestamp and frame_id) on the same topic, so Foxglove and Rerun display it natively;
- a `foxglove.RawImage` nested in another message (e.g. `blightscout.StereoCapture.left/right`) keeps its schema
  but its `data` becomes JPEG bytes, `encoding` becomes "jpeg" and `step` 0; `restore_raw_images` (used by
  replay) turns both back into rgb8 RawImage so that the pipeline sees what a camera sends (lossy: ~37 dB PSNR
  at q90, DATAPLANE §5).
Messages without RGB images pass through untouched (None is returned).
"""
from __future__ import annotations

import cv2
import numpy as np
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage

from recorder.pb_schema import file_descriptor_set, message_class

RAW_IMAGE = "foxglove.RawImage"
COMPRESSED_IMAGE = "foxglove.CompressedImage"
JPEG_ENCODINGS = ("rgb8", "bgr8", "mono8")
COMPRESSED_IMAGE_SCHEMA = file_descriptor_set(CompressedImage)
RAW_IMAGE_SCHEMA = file_descriptor_set(RawImage)


def encode_jpeg(img_msg, quality: int) -> bytes:
    """JPEG bytes of a RawImage-like message (width, height, encoding, step, data) with cv2 (7.8 ms at 1440x1088)."""
    ch = 1 if img_msg.encoding == "mono8" else 3
    step = img_msg.step or img_msg.width * ch
    arr = np.frombuffer(img_msg.data, np.uint8)
    if arr.size < step * img_msg.height:
        raise ValueError(f"RawImage: data has {arr.size} bytes, expected step*height = {step * img_msg.height}")
    arr = arr[: step * img_msg.height].reshape(img_msg.height, step)[:, : img_msg.width * ch]
    arr = arr.reshape(img_msg.height, img_msg.width, ch) if ch == 3 else arr.reshape(img_msg.height, img_msg.width)
    if img_msg.encoding == "rgb8":
        arr = cv2.cvtColor(arr, cv2.COLOR_RGB2BGR)
    ok, buf = cv2.imencode(".jpg", arr, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise RuntimeError("cv2.imencode failed")
    return buf.tobytes()


def decode_jpeg_rgb(data: bytes) -> np.ndarray:
    """HxWx3 RGB uint8 from JPEG bytes (mono JPEGs come back as 3 equal channels)."""
    bgr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if bgr is None:
        raise ValueError("not a decodable JPEG")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def _raw_image_fields(desc) -> list[str]:
    return [f.name for f in desc.fields if f.message_type is not None and f.message_type.full_name == RAW_IMAGE
            and not _is_repeated(f)]


def _is_repeated(f) -> bool:
    if hasattr(f, "is_repeated"):       # protobuf >= 6
        return bool(f.is_repeated)
    return f.label == f.LABEL_REPEATED


class JpegReencoder:
    """Converts serialized messages carrying RGB/mono RawImages to JPEG (see module docstring)."""

    def __init__(self, quality: int):
        if not 1 <= quality <= 100:
            raise ValueError(f"jpeg_quality: must be in [1, 100], got {quality}")
        self.quality = quality
        self._fields: dict[tuple[str, bytes], list[str]] = {}

    def convert(self, schema_name: str, schema_encoding: str, schema_data: bytes,
                payload: bytes) -> tuple[str, bytes, bytes] | None:
        """(schema_name, schema_data, payload) after re-encoding, or None when nothing changes."""
        if schema_encoding != "protobuf":
            return None
        if schema_name == RAW_IMAGE:
            img = RawImage.FromString(payload)
            if img.encoding not in JPEG_ENCODINGS:
                return None
            out = CompressedImage(frame_id=img.frame_id, format="jpeg", data=encode_jpeg(img, self.quality))
            out.timestamp.CopyFrom(img.timestamp)
            return COMPRESSED_IMAGE, COMPRESSED_IMAGE_SCHEMA, out.SerializeToString()
        key = (schema_name, schema_data)
        fields = self._fields.get(key)
        if fields is None:
            fields = _raw_image_fields(message_class(schema_name, schema_data).DESCRIPTOR)
            self._fields[key] = fields
        if not fields:
            return None
        msg = message_class(schema_name, schema_data).FromString(payload)
        changed = False
        for name in fields:
            if not msg.HasField(name):
                continue
            img = getattr(msg, name)
            if img.encoding in JPEG_ENCODINGS and img.data:
                img.data = encode_jpeg(img, self.quality)
                img.encoding = "jpeg"
                img.step = 0
                changed = True
        return (schema_name, schema_data, msg.SerializeToString()) if changed else None


def restore_raw_images(schema_name: str, schema_data: bytes, payload: bytes) -> tuple[str, bytes, bytes] | None:
    """Undo `JpegReencoder` for replay: CompressedImage(jpeg) -> RawImage rgb8; nested "jpeg" RawImage -> rgb8.

    Returns (schema_name, schema_data, payload) or None when the message holds no JPEG image.
    """
    if schema_name == COMPRESSED_IMAGE:
        c = CompressedImage.FromString(payload)
        if c.format.lower() not in ("jpeg", "jpg"):
            return None
        rgb = decode_jpeg_rgb(c.data)
        img = RawImage(frame_id=c.frame_id, width=rgb.shape[1], height=rgb.shape[0], encoding="rgb8",
                       step=rgb.shape[1] * 3, data=rgb.tobytes())
        img.timestamp.CopyFrom(c.timestamp)
        return RAW_IMAGE, RAW_IMAGE_SCHEMA, img.SerializeToString()
    cls = message_class(schema_name, schema_data)
    fields = _raw_image_fields(cls.DESCRIPTOR)
    if not fields:
        return None
    msg = cls.FromString(payload)
    changed = False
    for name in fields:
        if msg.HasField(name) and getattr(msg, name).encoding == "jpeg":
            img = getattr(msg, name)
            rgb = decode_jpeg_rgb(img.data)
            img.data, img.encoding, img.step = rgb.tobytes(), "rgb8", rgb.shape[1] * 3
            img.width, img.height = rgb.shape[1], rgb.shape[0]
            changed = True
    return (schema_name, schema_data, msg.SerializeToString()) if changed else None
