"""The [calib] config section: TOML tables -> the options dataclasses, range errors named, and the CLI
using the section when a setup has one."""
from __future__ import annotations

import tomllib
import types

import pytest

from blightscout.commands.calib import calib_config
from blightscout.config_loader import ConfigError, from_dict
from calib.config import CalibConfig

TOML = """
[calib.stereo]
min_views = 8
max_view_error_px = 0.5
coverage_grid = [4, 3]
[calib.handeye]
methods = ["PARK", "DANIILIDIS"]
[calib.markers]
crook_ids_below = 7
class_overrides = { "3" = 1 }
[calib.live]
settle_s = 1.0
[calib.live.handeye_poses]
n_poses = 8
tilts_deg = [10.0, 25.0]
"""


def test_section_builds_every_options_dataclass():
    cfg = from_dict(CalibConfig, tomllib.loads(TOML)["calib"], "calib")
    assert cfg.stereo.min_views == 8 and cfg.stereo.coverage_grid == (4, 3)
    assert cfg.handeye.methods == ("PARK", "DANIILIDIS")
    assert cfg.markers.class_of(3) == 1 and cfg.markers.class_of(6) == 0 and cfg.markers.class_of(7) == 1
    assert cfg.live.settle_s == 1.0 and cfg.live.handeye_poses.n_poses == 8
    assert cfg.live.stereo_poses.n_poses == 15  # untouched sub-table keeps the stereo defaults
    assert calib_config(types.SimpleNamespace(calib=cfg)) is cfg
    assert isinstance(calib_config(types.SimpleNamespace()), CalibConfig)


def test_bad_values_are_named():
    with pytest.raises((ConfigError, ValueError), match="min_views"):
        from_dict(CalibConfig, {"stereo": {"min_views": 1}}, "calib")
    with pytest.raises((ConfigError, ValueError), match="speed_scale"):
        from_dict(CalibConfig, {"live": {"speed_scale": 2.0}}, "calib")
    with pytest.raises(ConfigError, match="nope"):
        from_dict(CalibConfig, {"markers": {"nope": 1}}, "calib")
