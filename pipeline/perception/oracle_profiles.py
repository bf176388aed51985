"""Named parameter sets ("profiles") of the SIMULATED oracle's noise model (oracle.py), selected by
`[perception] oracle_profile`.

    "default"             the hand-set parameters of `OracleOptions` (every experiment table so far used them)
    "network-calibrated"  refitted so the oracle's per-instance P(detect) per distance band and its false
                          positives per image match the shipped network models/symptom_fcn_sim.onnx on its
                          held-out trees (docs/results/oracle_calibration_2026-12-16.md; reproduce with
                          `python -m training.calibrate_oracle --fit`)

A profile lists only the noise-model fields it changes. `apply_oracle_profile` sets them on an `OracleOptions`
wherever the field still holds the default profile's value, so a key given explicitly in [perception.oracle]
with a non-default value wins over the profile, and applying a profile twice changes nothing (the resolved
config written into a run directory loads back to the same options).
"""
from __future__ import annotations

from dataclasses import fields, replace

from pipeline.perception.oracle import OracleOptions

DEFAULT_PROFILE = "default"

#: name -> {OracleOptions field: value}. Where each calibrated value came from: the fit of
#: training/calibrate_oracle.py (least squares on the per-band P(detect) of the network, the FP rate set to the
#: network's false-positive detections per image minus the oracle's expected wrong-class ones), run as
#: `python -m training.calibrate_oracle --trees 1016-1019 --views 40 --close-views 15 --fit --out DIR` (held-out
#: trees of the model card, 220 views), commit of docs/results/oracle_calibration_2026-12-16.md.
ORACLE_PROFILES: dict[str, dict[str, object]] = {
    DEFAULT_PROFILE: {},
    "network-calibrated": {
        "p_detect_max_by_class": (0.589, 1.0),  # crook, canker: the network finds thin crooks far less often
        "pixels_half": 151.0,
        "distance_half_m": 0.843,
        "distance_width_m": 0.0404,             # the network's recall falls off sharply beyond ~0.85 m
        "detect_quality_exponent": 0.681,
        "angle_exponent": 2.16,
        "fp_rate_per_image": 0.914,             # the network's 0.87 false-positive detections per image
    },
}


def oracle_profile_fields(name: str) -> dict[str, object]:
    """The fields profile `name` sets; ValueError naming the known profiles for an unknown one."""
    if name not in ORACLE_PROFILES:
        raise ValueError(f"oracle_profile: unknown profile {name!r} (known: {', '.join(map(repr, ORACLE_PROFILES))})")
    return ORACLE_PROFILES[name]


def apply_oracle_profile(options: OracleOptions, name: str) -> OracleOptions:
    """`options` with profile `name`'s values on every field it lists that still holds the default value
    (module docstring); the same object when nothing changes."""
    defaults = OracleOptions()
    known = {f.name for f in fields(OracleOptions)}
    changes = {}
    for key, value in oracle_profile_fields(name).items():
        if key not in known:  # a typo in the table above: fail loudly rather than ignore it
            raise ValueError(f"oracle_profile {name!r}: {key!r} is not an OracleOptions field")
        if getattr(options, key) == getattr(defaults, key):
            changes[key] = value
    return replace(options, **changes) if changes else options


__all__ = ["DEFAULT_PROFILE", "ORACLE_PROFILES", "apply_oracle_profile", "oracle_profile_fields"]
