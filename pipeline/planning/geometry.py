"""Pose helpers for viewpoint planning: 4x4 homogeneous poses, shortest-arc rotations, look-at.

All poses are ``T_map_cam``: the camera's optical frame (z forward, x right, y down) expressed in the map
frame (the robot's base footprint, z up), as 4x4 float64 matrices; metres and radians.
"""
from __future__ import annotations

import numpy as np

#: Start camera of the paper's runs (UPSTREAM.md §2.1): position in the footprint frame after moving to the
#: home joints [0, -45, -45, 0, 0, 90] deg, optical axis along -y, image-right = -x, image-down = -z.
PAPER_START_CAMERA_POSITION = np.array([0.030, -0.487, 1.421])
PAPER_START_CAMERA_ROTATION = np.array([[-1.0, 0.0, 0.0],
                                        [0.0, 0.0, -1.0],
                                        [0.0, -1.0, 0.0]])


def make_pose(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """T (...,4,4) from rotations R (...,3,3) and translations t (...,3)."""
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    shape = np.broadcast_shapes(R.shape[:-2], t.shape[:-1])
    T = np.zeros(shape + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def paper_start_pose() -> np.ndarray:
    """T_map_cam of the paper's start (home) camera: (0.030, -0.487, 1.421) m looking along -y."""
    return make_pose(PAPER_START_CAMERA_ROTATION, PAPER_START_CAMERA_POSITION)


def check_pose(T: np.ndarray, what: str = "T_map_cam") -> np.ndarray:
    """T as float64 (4,4) if it is a finite rigid transform, else ValueError naming `what`."""
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ValueError(f"{what}: must be a finite 4x4 matrix, got shape {T.shape}")
    R = T[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0.0:
        raise ValueError(f"{what}: rotation part is not orthonormal with det +1")
    if not np.allclose(T[3], [0.0, 0.0, 0.0, 1.0]):
        raise ValueError(f"{what}: last row must be [0, 0, 0, 1], got {T[3].tolist()}")
    return T


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The minimal (shortest-arc) rotation R (...,3,3) with R a = b for unit vectors a, b (...,3).

    Rodrigues with axis a x b and angle acos(a.b): R = I + [v]x + [v]x^2 / (1 + c), v = a x b, c = a.b.
    For antiparallel vectors (c = -1) the rotation is pi about an axis perpendicular to a.
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    a, b = np.broadcast_arrays(a, b)
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b / np.linalg.norm(b, axis=-1, keepdims=True)
    v = np.cross(a, b)
    c = np.sum(a * b, axis=-1)
    K = np.zeros(a.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2] = -v[..., 2], v[..., 1]
    K[..., 1, 0], K[..., 1, 2] = v[..., 2], -v[..., 0]
    K[..., 2, 0], K[..., 2, 1] = -v[..., 1], v[..., 0]
    anti = c < -1.0 + 1e-9
    denom = np.where(anti, 1.0, 1.0 + c)
    R = np.eye(3) + K + (K @ K) / denom[..., None, None]
    if np.any(anti):
        # pi rotation about any axis n perpendicular to a: R = 2 n n^T - I
        aa = a[anti]
        helper = np.where(np.abs(aa[:, :1]) < 0.9, np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]))
        n = np.cross(aa, helper)
        n /= np.linalg.norm(n, axis=-1, keepdims=True)
        R[anti] = 2.0 * n[:, :, None] * n[:, None, :] - np.eye(3)
    return R


def look_at_inherit_roll(positions: np.ndarray, targets: np.ndarray, R_ref: np.ndarray) -> np.ndarray:
    """Rotations (N,3,3) whose optical axis (z) points from positions (N,3) to targets (N,3).

    The orientation is R_min(z_ref -> dir) R_ref: the reference camera rotation R_ref (3,3) turned by the
    shortest arc, so the roll is inherited from R_ref (as the paper's `sampleViewsFromHemisphere`).
    """
    d = np.asarray(targets, dtype=np.float64) - np.asarray(positions, dtype=np.float64)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    z_ref = np.broadcast_to(R_ref[:, 2], d.shape)
    return rotation_between(z_ref, d) @ R_ref


def optical_axes(T: np.ndarray) -> np.ndarray:
    """Optical axes (...,3) (the z column of each pose's rotation) in the map frame."""
    return np.asarray(T)[..., :3, 2]
