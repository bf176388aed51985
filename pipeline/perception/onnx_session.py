"""Loading an ONNX Runtime session with one clear error for a missing or unloadable model file."""
from __future__ import annotations

from pathlib import Path

from pipeline.perception.errors import ModelFileError


def open_onnx_session(model_path: str | Path, intra_op_threads: int, what: str):
    """An `onnxruntime.InferenceSession` on the CPU provider for `model_path`.
    Raises ModelFileError naming the path and the component (`what`) when the file is absent or unloadable."""
    import onnxruntime as ort  # imported here so the package imports without ONNX Runtime

    path = Path(model_path).expanduser()
    if not str(model_path):
        raise ModelFileError(f"{what}: no model file configured (model_path is empty)")
    if not path.is_file():
        raise ModelFileError(f"{what}: model file {str(path)!r} does not exist")
    so = ort.SessionOptions()
    so.intra_op_num_threads = intra_op_threads
    so.inter_op_num_threads = 1
    so.log_severity_level = 4   # fatal only: a failing run raises, and the caller reports it in one line
    try:
        return ort.InferenceSession(str(path), sess_options=so, providers=["CPUExecutionProvider"])
    except Exception as exc:  # noqa: BLE001 - ORT raises several exception types for a bad file
        raise ModelFileError(f"{what}: cannot load model file {str(path)!r} with ONNX Runtime: {exc}") from exc


def describe_io(args) -> str:
    """'name[dims] type, ...' of ONNX Runtime NodeArgs, for error messages."""
    return ", ".join(f"{a.name}{list(a.shape)} {a.type}" for a in args) or "(none)"
