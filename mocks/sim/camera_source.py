"""SIMULATED image source for the fake stereo cameras: renders the sim tree from the arm's joint state.

Implements the capture engineer's ``ImageSource`` protocol (``render(capture_index, joint_state) ->
SourceFrame(left, right, extras)``), so a simulated capture travels the same path as a real one (trigger
board -> fake cameras -> camera service -> bus). The pose comes from forward kinematics of the joint state
sampled at the trigger (``RobotModel.fk_camera`` or any callable q -> T_map_leftoptical 4x4).

``extras`` of every frame (all SIMULATED ground truth, never available from real cameras):

- ``simulated``: True; ``source``: ``"sim:<tree name>"``;
- ``instance_ids``: int32 (H, W) symptom instance id per RAW left pixel, -1 none;
- ``instance_classes``: {instance id: class id} (0 shepherd's crook, 1 canker) for the whole tree;
- ``depth``: float32 (H, W) Z along the left optical axis in m (+inf: no surface);
- ``T_map_leftoptical``: the 4x4 pose the frame was rendered from; ``joint_positions``: q (6,) rad;
- ``capture_index``: the index given to ``render``.
"""
from __future__ import annotations

import threading
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from mocks.sim.renderer import StereoRenderer

try:  # the capture engineer's frame type, when present
    from mocks.fake_cameras import SourceFrame  # type: ignore[attr-defined]
except ImportError:  # pragma: no cover - until mocks/fake_cameras.py lands
    @dataclass
    class SourceFrame:  # type: ignore[no-redef]
        """One rendered stereo pair for the fake cameras: RAW RGB uint8 left/right and extras."""

        left: np.ndarray
        right: np.ndarray
        extras: dict = field(default_factory=dict)


def joint_positions(joint_state) -> np.ndarray:
    """q (6,) float64 rad from a joint state: an array/sequence, or an object with ``q`` or ``position``
    (ArmState, a JointState message)."""
    for attr in ("q", "position", "positions"):
        if hasattr(joint_state, attr):
            joint_state = getattr(joint_state, attr)
            break
    q = np.asarray(list(joint_state) if not isinstance(joint_state, np.ndarray) else joint_state,
                   dtype=np.float64).reshape(-1)
    if q.shape != (6,) or not np.all(np.isfinite(q)):
        raise ValueError(f"joint_state: expected 6 finite joint positions (rad), got {q!r}")
    return q


def pose_noise_seed(q: np.ndarray) -> int:
    """The sensor-noise seed of a SIMULATED capture at joints q: a hash of q (rounded to 1e-9 rad), not of
    the trigger count, so a capture retried after a miss (e.g. a timeout on a loaded machine) sees the same
    image, and the same config and seed give the same run."""
    return zlib.crc32(np.round(np.asarray(q, dtype=np.float64), 9).tobytes()) & 0x3FFFFFFF


class SimCameraSource:
    """SIMULATED ``ImageSource``: renders ``renderer``'s tree from the camera pose FK(q).

    ``fk_camera`` is a ``robot_model.kinematics.RobotModel`` (its ``fk_camera`` is used) or any callable
    q (6,) -> T_map_leftoptical (4x4). Calls are serialized (FK models are not thread-safe)."""

    simulated = True

    def __init__(self, renderer: StereoRenderer,
                 fk_camera: Callable[[np.ndarray], np.ndarray] | object):
        self.renderer = renderer
        fk = getattr(fk_camera, "fk_camera", fk_camera)
        if not callable(fk):
            raise TypeError(f"fk_camera: expected a RobotModel or a callable q -> 4x4, got {type(fk_camera).__name__}")
        self._fk = fk
        self._lock = threading.Lock()

    @property
    def name(self) -> str:
        return f"sim:{self.renderer.tree.name}"

    @property
    def camera_info_left(self):
        """The left CameraInfo at the rendered resolution (publish this as the calibration)."""
        return self.renderer.left_info

    @property
    def camera_info_right(self):
        return self.renderer.right_info

    @property
    def size(self) -> tuple[int, int]:
        return (self.renderer.width, self.renderer.height)

    def render(self, capture_index: int, joint_state) -> SourceFrame:
        """Render the SIMULATED pair seen at joint state ``joint_state`` (sensor noise seeded by the pose,
        `pose_noise_seed`).

        ``joint_state`` None (no joint sample at the trigger) raises ValueError: the image is rendered only from
        the arm's state at its trigger. (Reusing the last rendered pose made a capture whose arm samples reached
        the history late, on a busy machine, show the previous viewpoint under the current one's joint state.)
        ``extras["joint_state_missing"]`` is always False (kept for readers of the extras)."""
        if joint_state is None:
            raise ValueError(f"{self.name}: capture {capture_index} has no joint state at its trigger (the arm's "
                             f"state samples did not reach the joint history in time): not rendered")
        with self._lock:
            q = joint_positions(joint_state)
            T = np.asarray(self._fk(q), dtype=np.float64)
            frame = self.renderer.render(T, noise_seed=pose_noise_seed(q))
        extras = {
            "simulated": True,
            "source": self.name,
            "instance_ids": frame.instance_ids_left,
            "instance_classes": dict(frame.instances),
            "depth": frame.depth_left,
            "T_map_leftoptical": frame.T_map_leftoptical,
            "joint_positions": q,
            "capture_index": int(capture_index),
            "joint_state_missing": False,
        }
        return SourceFrame(frame.left, frame.right, extras)
