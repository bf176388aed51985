"""Primitive collision geometry of the xArm6 and its camera rig: capsules in the link frames.

A capsule is the set of points within `radius_m` of the segment a..b (link frame, m). The sizes are
measured from UFACTORY's xArm6 drawings and enclose the links' outer shells with ~1 cm slack; the camera
rig capsules enclose the two Firefly cameras and the flash bar of the paper's rig (UPSTREAM §5.4).
Link indices: 0 = link_base, 1..6 = link1..link6 (link6 = flange).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Capsule:
    """A capsule rigidly attached to link `link` (0..6): segment a -> b (link frame, m) and radius (m)."""

    name: str
    link: int
    a: tuple[float, float, float]
    b: tuple[float, float, float]
    radius_m: float


ARM_CAPSULES: tuple[Capsule, ...] = (
    Capsule("base_column", 0, (0.0, 0.0, 0.02), (0.0, 0.0, 0.17), 0.065),
    Capsule("shoulder", 1, (0.0, 0.0, -0.11), (0.0, 0.0, 0.0), 0.06),
    Capsule("upper_arm", 2, (0.0, 0.0, 0.0), (0.0, -0.2845, 0.0), 0.055),
    Capsule("elbow", 2, (0.0, -0.2845, 0.0), (0.0535, -0.2845, 0.0), 0.055),
    Capsule("elbow_offset", 3, (0.0, 0.0, 0.0), (0.0775, 0.0, 0.0), 0.055),
    Capsule("forearm", 3, (0.0775, 0.0, 0.0), (0.0775, 0.3425, 0.0), 0.05),
    Capsule("wrist1", 4, (0.0, 0.0, -0.06), (0.0, 0.0, 0.0), 0.05),
    Capsule("wrist2_offset", 5, (0.0, 0.0, 0.0), (0.076, 0.0, 0.0), 0.045),
    Capsule("wrist2", 5, (0.076, 0.0, 0.0), (0.076, 0.097, 0.0), 0.045),
    Capsule("flange", 6, (0.0, 0.0, -0.03), (0.0, 0.0, 0.0), 0.04),
    Capsule("camera_mount", 6, (0.0, -0.03, 0.01), (0.0, -0.055, 0.07), 0.03),
    Capsule("stereo_camera", 6, (-0.05, -0.055, 0.095), (0.05, -0.055, 0.095), 0.035),
)


def capsule_arrays(capsules=ARM_CAPSULES) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(link (C,) int64, a (C,3), b (C,3), radius (C,)) arrays of a capsule list."""
    link = np.array([c.link for c in capsules], dtype=np.int64)
    a = np.array([c.a for c in capsules], dtype=float)
    b = np.array([c.b for c in capsules], dtype=float)
    r = np.array([c.radius_m for c in capsules], dtype=float)
    return link, a, b, r
