"""The xArm6 joint-limit tables per serial series, chosen the way the SDK chooses them."""
from __future__ import annotations

import math

import numpy as np
import pytest

from robot_model import xarm6
from robot_model.xarm6 import LIMIT_TABLES, XARM6_LIMITS, limit_table_for_serial, limits_for_table


def test_tables_match_the_sdk():
    xconf = pytest.importorskip("xarm.core.config.x_config").XCONF
    sdk = xconf.Robot.JOINT_LIMITS[6]
    for name, key in (("xarm6-type6", 6), ("xarm6-sn1305", 61305)):
        lower, upper = LIMIT_TABLES[name]
        assert np.allclose(lower, [t[0] for t in sdk[key]]) and np.allclose(upper, [t[1] for t in sdk[key]])


def test_the_default_is_the_narrowest_known_table():
    # no arm connected (planning, dry runs, reachability): every series must accept what is planned
    for lower, upper in LIMIT_TABLES.values():
        assert np.all(XARM6_LIMITS.lower >= lower - 1e-12) and np.all(XARM6_LIMITS.upper <= upper + 1e-12)
    assert XARM6_LIMITS.upper[1] == pytest.approx(2.024581) and XARM6_LIMITS.lower[2] == pytest.approx(-3.822271)
    assert XARM6_LIMITS.upper[2] == pytest.approx(0.174532) and XARM6_LIMITS.lower[1] == pytest.approx(-2.042035)
    assert np.allclose(xarm6.JOINT_UPPER, XARM6_LIMITS.upper) and xarm6.JOINT_UPPER[4] == math.pi


@pytest.mark.parametrize("serial, table", [
    ("XI1200FAKE01", "xarm6-type6"), ("XI1304A1B2C3", "xarm6-type6"), ("XI1305A1B2C3", "xarm6-sn1305"),
    ("XS2021ABCDEF", "xarm6-sn1305"), ("XI8499ABCDEF", "xarm6-sn1305"), ("XI8500ABCDEF", "xarm6-type6"),
    ("", "xarm6-narrowest"), (None, "xarm6-narrowest"),
])
def test_serial_picks_the_sdk_table(serial, table):
    assert limit_table_for_serial(serial) == table


def test_unreadable_serial_is_refused():
    with pytest.raises(ValueError, match="digits"):
        limit_table_for_serial("FAKE_SN")


def test_limits_for_table_keeps_the_rates():
    lim = limits_for_table("xarm6-type6")
    assert lim.upper[1] == pytest.approx(2.094395) and np.allclose(lim.velocity, XARM6_LIMITS.velocity)
