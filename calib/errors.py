"""The one error type of the calibration steps (board detection, stereo, hand-eye, markers).

It derives from :class:`calib.camera_info.CalibrationError` so a caller catching that catches every
calibration problem; ``source`` names the input (an image file, a recording, a view index) and ``key`` the
step or parameter that failed.
"""
from __future__ import annotations

from pathlib import Path

from calib.camera_info import CalibrationError


class CalibrationFailed(CalibrationError):
    """A calibration step cannot produce a trustworthy result from its input (no board found, too few
    views, a board of other dimensions, inconsistent image sizes, ...). The message says what and where."""

    def __init__(self, source: str | Path | None, step: str, problem: str):
        super().__init__(source if source is not None else "<input>", step, problem)
