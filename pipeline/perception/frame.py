"""`StereoFrame`: one synchronized stereo capture as the perception pipeline receives it."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pipeline.perception.errors import FrameError


@dataclass
class StereoFrame:
    """One hardware-triggered stereo capture.

    Fields:
        capture_id: capture counter (monotonic per run).
        stamp_ns: trigger time, integer nanoseconds.
        left, right: RAW (distorted, unrectified) RGB uint8 images, H x W x 3, at the sensor resolution of
            the camera_info files (1440 x 1080 for the rig).
        T_map_cam: 4x4 pose of the LEFT optical frame in the map frame (z forward, x right, y down),
            i.e. p_map = T_map_cam @ p_cam, taken from the joint state at trigger time and the camera mount.
        instance_ids: optional int32 H x W image in the RAW left camera (-1 = no instance); only simulated
            captures carry it (the renderer's ground-truth instance ids, used by the oracle detector).
        instance_classes: optional {instance_id: class_id} for the ids in `instance_ids`
            (0 shepherd's crook, 1 canker; any other class id is non-symptom geometry such as bark).
        simulated: True when the images come from the simulator rather than the cameras.
    """

    capture_id: int
    stamp_ns: int
    left: np.ndarray
    right: np.ndarray
    T_map_cam: np.ndarray
    instance_ids: np.ndarray | None = None
    instance_classes: dict[int, int] | None = field(default=None)
    simulated: bool = False

    def __post_init__(self) -> None:
        for name in ("left", "right"):
            img = getattr(self, name)
            if not isinstance(img, np.ndarray) or img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
                got = (f"{type(img).__name__}" if not isinstance(img, np.ndarray)
                       else f"{img.dtype} {img.shape}")
                raise FrameError(f"StereoFrame.{name}: must be a uint8 H x W x 3 RGB image, got {got}")
        if self.left.shape != self.right.shape:
            raise FrameError(f"StereoFrame: left and right must have the same shape, got {self.left.shape} "
                             f"and {self.right.shape}")
        T = np.asarray(self.T_map_cam, dtype=np.float64)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)) or not np.allclose(T[3], [0, 0, 0, 1]):
            raise FrameError(f"StereoFrame.T_map_cam: must be a finite 4x4 homogeneous transform, got {T.shape}")
        self.T_map_cam = T
        if self.instance_ids is not None:
            ids = self.instance_ids
            if not isinstance(ids, np.ndarray) or ids.shape != self.left.shape[:2] or ids.dtype != np.int32:
                got = f"{ids.dtype} {ids.shape}" if isinstance(ids, np.ndarray) else type(ids).__name__
                raise FrameError(f"StereoFrame.instance_ids: must be int32 {self.left.shape[:2]} "
                                 f"(-1 = none), got {got}")
            if self.instance_classes is None:
                raise FrameError("StereoFrame.instance_classes: required when instance_ids is given")
