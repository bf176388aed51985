"""Ultralytics-style letterboxing: resize keeping the aspect ratio, pad to the model's input size."""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class LetterboxTransform:
    """Maps letterboxed input pixels to image pixels: x_img = (x_lb - pad_left) / scale (same for y)."""

    scale: float
    pad_left: int
    pad_top: int

    def to_image(self, xy_lb: np.ndarray) -> np.ndarray:
        """(..., 2k) alternating x, y letterbox coordinates -> image coordinates."""
        out = np.array(xy_lb, dtype=np.float64, copy=True)
        out[..., 0::2] = (out[..., 0::2] - self.pad_left) / self.scale
        out[..., 1::2] = (out[..., 1::2] - self.pad_top) / self.scale
        return out

    def to_letterbox(self, xy_img: np.ndarray) -> np.ndarray:
        out = np.array(xy_img, dtype=np.float64, copy=True)
        out[..., 0::2] = out[..., 0::2] * self.scale + self.pad_left
        out[..., 1::2] = out[..., 1::2] * self.scale + self.pad_top
        return out


def letterbox(image: np.ndarray, width: int, height: int, pad_value: int = 114
              ) -> tuple[np.ndarray, LetterboxTransform]:
    """Resize `image` (H x W x C) by r = min(height/H, width/W) (linear) and pad it centred to height x width
    with `pad_value`, as Ultralytics' LetterBox(auto=False, center=True) does."""
    h, w = image.shape[:2]
    r = min(height / h, width / w)
    nw, nh = int(round(w * r)), int(round(h * r))
    dw, dh = (width - nw) / 2.0, (height - nh) / 2.0
    top, bottom = int(round(dh - 0.1)), int(round(dh + 0.1))
    left, right = int(round(dw - 0.1)), int(round(dw + 0.1))
    # keep the output exactly height x width whatever the rounding did
    bottom, right = height - nh - top, width - nw - left
    resized = image if (nw, nh) == (w, h) else cv2.resize(image, (nw, nh), interpolation=cv2.INTER_LINEAR)
    out = cv2.copyMakeBorder(resized, top, bottom, left, right, cv2.BORDER_CONSTANT,
                             value=(pad_value,) * (image.shape[2] if image.ndim == 3 else 1))
    return out, LetterboxTransform(r, left, top)
