"""Calibration captures on disk: a folder of stereo image pairs, optionally with the arm's joint states.

Layout (what ``calib stereo`` / ``handeye`` / ``markers`` read from a folder)::

    DIR/left_<key>.png   DIR/right_<key>.png     # raw images of one trigger (.png, .jpg, .bmp, .tif)
    DIR/joints.yaml                              # handeye/markers only: <key>: [q1, ..., q6]  (rad)

``<key>`` is any text (e.g. 000, 001); pairs are sorted by it. Recordings (MCAP) are read by the CLI
(``blightscout.commands.calib``): calib does not import the bus.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import yaml

from calib.errors import CalibrationFailed

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


@dataclass
class StereoCaptureData:
    """One stereo capture: its name, raw left/right images (grey or RGB), the joint state (rad) if known,
    and whether it was SIMULATED."""

    name: str
    left: np.ndarray
    right: np.ndarray
    joints: np.ndarray | None = None
    simulated: bool = False


def _read(path: Path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise CalibrationFailed(path, "image", "cannot be read as an image")
    if img.ndim == 3 and img.shape[2] == 4:
        img = img[:, :, :3]
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)  # the bus and the detectors use RGB
    if img.dtype != np.uint8:
        img = cv2.convertScaleAbs(img, alpha=255.0 / max(1, int(img.max())))
    return img


def load_capture_folder(folder: str | Path, need_joints: bool = False) -> list[StereoCaptureData]:
    """The pairs ``left_<key>.*`` / ``right_<key>.*`` of ``folder`` (sorted by key), with ``joints.yaml``
    when present (required with ``need_joints``). One CalibrationFailed for a missing partner image, an
    empty folder, or a missing/malformed joint state."""
    folder = Path(folder)
    if not folder.is_dir():
        raise CalibrationFailed(folder, "input", "not a directory")
    files = [p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES]
    left = {p.stem[len("left_"):]: p for p in files if p.stem.startswith("left_")}
    right = {p.stem[len("right_"):]: p for p in files if p.stem.startswith("right_")}
    if not left and not right:
        raise CalibrationFailed(folder, "input", "no left_<key>.png / right_<key>.png image pairs in the folder")
    lonely = sorted(set(left) ^ set(right))
    if lonely:
        k = lonely[0]
        have = left.get(k) or right.get(k)
        raise CalibrationFailed(have, "input", f"{have.name} has no partner "
                                f"{'right' if k in left else 'left'}_{k}.* image ({len(lonely)} unpaired)")
    joints = None
    jpath = folder / "joints.yaml"
    if jpath.exists():
        try:
            doc = yaml.safe_load(jpath.read_text()) or {}
        except yaml.YAMLError as e:
            raise CalibrationFailed(jpath, "<yaml>", f"not valid YAML: {e}") from None
        if not isinstance(doc, dict):
            raise CalibrationFailed(jpath, "<document>", "expected a mapping <key>: [q1..q6] (rad)")
        joints = {str(k): v for k, v in doc.items()}
    elif need_joints:
        raise CalibrationFailed(jpath, "joints", "missing: hand-eye and marker surveys need the joint state of "
                                "every capture (<key>: [q1, ..., q6] in rad)")
    out = []
    for k in sorted(left):
        q = None
        if joints is not None:
            if k not in joints:
                if need_joints:
                    raise CalibrationFailed(jpath, k, f"no joint state for the pair left_{k}/right_{k}")
            else:
                try:
                    q = np.asarray(joints[k], dtype=np.float64).reshape(-1)
                except (TypeError, ValueError):
                    raise CalibrationFailed(jpath, k, f"expected 6 numbers (rad), got {joints[k]!r}") from None
                if q.shape != (6,) or not np.all(np.isfinite(q)):
                    raise CalibrationFailed(jpath, k, f"expected 6 finite joint angles (rad), got {joints[k]!r}")
        out.append(StereoCaptureData(k, _read(left[k]), _read(right[k]), q))
    return out


def save_capture_folder(captures: list[StereoCaptureData], folder: str | Path) -> Path:
    """Write ``captures`` in the folder layout above (PNG; joints.yaml when joint states are known)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    joints = {}
    for c in captures:
        for tag, img in (("left", c.left), ("right", c.right)):
            arr = cv2.cvtColor(img, cv2.COLOR_RGB2BGR) if img.ndim == 3 else img
            cv2.imwrite(str(folder / f"{tag}_{c.name}.png"), arr)
        if c.joints is not None:
            joints[c.name] = [float(v) for v in c.joints]
    if joints:
        (folder / "joints.yaml").write_text(yaml.safe_dump(joints, sort_keys=True))
    return folder
