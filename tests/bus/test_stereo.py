"""StereoAssembler joins a pairing and its two images in any order; legacy captures pass through."""
from __future__ import annotations

import itertools

import numpy as np
import pytest

from bus import messages as m
from bus.stereo import StereoAssembler, has_pixels, split_capture


def _full(i: int) -> m.StereoCapture:
    cap = m.StereoCapture(capture_id=f"c{i}", trigger_seq=i, trigger_stamp_ns=1000 + i)
    for side, value in (("left", 10 + i), ("right", 20 + i)):
        img = getattr(cap, side)
        img.width, img.height, img.encoding, img.step = 4, 2, "rgb8", 12
        img.data = np.full(24, value, np.uint8).tobytes()
        img.frame_id = f"camera_{side}_optical_frame"
    return cap


@pytest.mark.parametrize("order", list(itertools.permutations(range(3))))
def test_three_messages_in_any_order_make_one_capture(order):
    parts = split_capture(_full(1))
    assert not has_pixels(parts[0]) and parts[1].timestamp.ToNanoseconds() == 1001
    asm = StereoAssembler()
    results = [asm.add(type(parts[k]).DESCRIPTOR.full_name, parts[k]) for k in order]
    assert results[:2] == [None, None]
    full = results[2]
    assert full.capture_id == "c1" and full.left.data == _full(1).left.data and full.right.data == _full(1).right.data


def test_legacy_capture_is_complete_and_unmatched_parts_are_forgotten():
    asm = StereoAssembler(max_pending=2)
    assert asm.add("blightscout.StereoCapture", _full(0)).capture_id == "c0"
    pairing, left, right = split_capture(_full(5))
    asm.add("foxglove.RawImage", left)
    for i in range(6, 9):                            # three newer images push the left one of c5 out
        asm.add("foxglove.RawImage", split_capture(_full(i))[1])
    asm.add("foxglove.RawImage", right)
    assert asm.add("blightscout.StereoCapture", pairing) is None
    assert asm.add("foxglove.Log", m.Log()) is None


def test_compressed_images_are_carried_as_jpeg_raw_images():
    pairing, left, right = split_capture(_full(2))
    jpeg = m.CompressedImage(frame_id=left.frame_id, format="jpeg", data=b"\xff\xd8fake")
    jpeg.timestamp.CopyFrom(left.timestamp)
    asm = StereoAssembler()
    asm.add("foxglove.CompressedImage", jpeg)
    asm.add("foxglove.RawImage", right)
    full = asm.add("blightscout.StereoCapture", pairing)
    assert full.left.encoding == "jpeg" and full.left.data == b"\xff\xd8fake" and full.right.encoding == "rgb8"
