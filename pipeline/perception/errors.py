"""Errors raised by the perception pipeline: one clear message naming what was expected and what was found."""
from __future__ import annotations


class PerceptionError(RuntimeError):
    """Base class of perception errors."""


class ModelFileError(PerceptionError, FileNotFoundError):
    """A configured model file does not exist or cannot be loaded by ONNX Runtime."""


class ModelContractError(PerceptionError, ValueError):
    """An ONNX model's inputs or outputs do not match what the runner expects (names, ranks, shapes)."""


class FrameError(PerceptionError, ValueError):
    """A StereoFrame is malformed (image shapes, dtypes, pose)."""
