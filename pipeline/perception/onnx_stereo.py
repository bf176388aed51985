"""ONNX Runtime runner for FoundationStereo-class disparity models (PERCEPTION.md §4.2).

Contract (FoundationStereo's `scripts/make_onnx.py`): inputs `left` and `right`, float32 [B, 3, H, W] RGB
0-255 (the graph normalises), rectified; output `disp` float32 [B, 1, H, W] (or [B, H, W]): left-view
disparity in pixels at the input resolution. H and W are fixed at export; a pair of another size is resized
to the model's size and the disparity resized back and scaled by the width ratio.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from pipeline.perception.errors import ModelContractError
from pipeline.perception.onnx_session import describe_io, open_onnx_session
from pipeline.perception.stereo import filter_speckles


@dataclass
class OnnxStereoOptions:
    """Options of `OnnxStereoMatcher` (TOML section [perception.onnx_stereo]).

    model_path: the .onnx file.
    left_input, right_input, output: tensor names in the model.
    channel_order: "RGB" (FoundationStereo's own export) or "BGR" (the paper's code fed B, G, R: UPSTREAM §9.18).
    intra_op_threads: ONNX Runtime threads.
    speckle_max_size_px, speckle_max_diff_px: the paper's speckle post-filter (0 size disables).
    """

    model_path: str = ""
    left_input: str = "left"
    right_input: str = "right"
    output: str = "disp"
    channel_order: str = "RGB"
    intra_op_threads: int = 2
    speckle_max_size_px: int = 120
    speckle_max_diff_px: float = 1.0

    def __post_init__(self) -> None:
        if self.channel_order not in ("RGB", "BGR"):
            raise ValueError(f"channel_order: must be 'RGB' or 'BGR', got {self.channel_order!r}")
        if self.intra_op_threads < 1:
            raise ValueError(f"intra_op_threads: must be >= 1, got {self.intra_op_threads}")
        if self.speckle_max_size_px < 0:
            raise ValueError(f"speckle_max_size_px: must be >= 0, got {self.speckle_max_size_px}")


class OnnxStereoMatcher:
    """`StereoMatcher` running a FoundationStereo-class ONNX model on the CPU with ONNX Runtime."""

    needs_color = True  # the model takes RGB for both views

    def __init__(self, options: OnnxStereoOptions):
        self.options = options
        self._session = open_onnx_session(options.model_path, options.intra_op_threads, "OnnxStereoMatcher")
        inputs = {a.name: a for a in self._session.get_inputs()}
        outputs = {a.name: a for a in self._session.get_outputs()}
        expected = (f"expected inputs {options.left_input!r} and {options.right_input!r} float32 [B, 3, H, W] "
                    f"and output {options.output!r} float32 [B, 1, H, W]")
        got = (f"got inputs {describe_io(self._session.get_inputs())}; "
               f"outputs {describe_io(self._session.get_outputs())}")
        where = f"OnnxStereoMatcher: model {options.model_path!r}"
        for name in (options.left_input, options.right_input):
            a = inputs.get(name)
            if a is None or len(a.shape) != 4 or a.shape[1] != 3 or a.type != "tensor(float)":
                raise ModelContractError(f"{where}: {expected}; {got}")
        out = outputs.get(options.output)
        if out is None or len(out.shape) not in (3, 4) or out.type != "tensor(float)":
            raise ModelContractError(f"{where}: {expected}; {got}")
        shape = inputs[options.left_input].shape
        # fixed export size, or None for a dynamic axis
        self.model_height = shape[2] if isinstance(shape[2], int) else None
        self.model_width = shape[3] if isinstance(shape[3], int) else None

    def compute(self, left_rect: np.ndarray, right_rect: np.ndarray) -> np.ndarray:
        """Left-view disparity (float32 px at the input resolution, 0 = none) of a rectified RGB pair."""
        h, w = left_rect.shape[:2]
        mh, mw = self.model_height or h, self.model_width or w

        def tensor(img: np.ndarray) -> np.ndarray:
            if (img.shape[1], img.shape[0]) != (mw, mh):
                img = cv2.resize(img, (mw, mh), interpolation=cv2.INTER_AREA)
            if self.options.channel_order == "BGR":
                img = img[..., ::-1]
            return np.ascontiguousarray(img.transpose(2, 0, 1)[None], dtype=np.float32)

        disp = self._session.run([self.options.output], {self.options.left_input: tensor(left_rect),
                                                         self.options.right_input: tensor(right_rect)})[0]
        disp = np.asarray(disp, dtype=np.float32).reshape(disp.shape[-2], disp.shape[-1])
        if disp.shape != (mh, mw):
            raise ModelContractError(f"OnnxStereoMatcher: output {self.options.output!r} has shape {disp.shape}, "
                                     f"expected the input's H x W = {(mh, mw)}")
        if (mw, mh) != (w, h):
            disp = cv2.resize(disp, (w, h), interpolation=cv2.INTER_NEAREST) * np.float32(w / mw)
        return filter_speckles(disp, self.options.speckle_max_size_px, self.options.speckle_max_diff_px)
