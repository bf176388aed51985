"""The per-inspection time budget and the information stop (pipeline/planning/early_stop.py)."""
from __future__ import annotations

import math

import pytest

from pipeline.planning.early_stop import EarlyStop


def test_information_stop_needs_patience_steps_below_the_ratio_of_the_peak():
    rule = EarlyStop(gain_ratio=0.4, patience=2)
    gains = [6.6, 6.0, 4.0]
    assert rule.information_low(gains) is None                 # 4.0 >= 0.4 x 6.6
    assert rule.information_low(gains + [2.5]) is None         # one step below 2.64, patience is 2
    why = rule.information_low(gains + [2.5, 2.6])
    assert why is not None and "0.4 x the peak 6.600" in why and "2 planning steps" in why
    assert rule.information_low(gains + [2.5, 3.0]) is None    # the streak broke: not two in a row


def test_information_stop_ignores_steps_without_a_gain_and_is_off_at_zero():
    rule = EarlyStop(gain_ratio=0.5, patience=1)
    assert rule.information_low([None, math.nan]) is None      # baseline: no gain, never stops on it
    assert rule.information_low([4.0, None, 1.0]) is not None
    assert rule.information_low([0.0, 0.0]) is None            # a zero peak says nothing
    assert EarlyStop().information_low([9.0, 0.1, 0.1, 0.1]) is None


def test_time_budget_counts_the_next_views_motion():
    rule = EarlyStop(time_budget_s=40.0)
    assert rule.time_exceeded(37.0, 2.5) is None
    why = rule.time_exceeded(38.0, 2.5)
    assert why is not None and "40 s" in why and "40.5 s" in why
    assert EarlyStop().time_exceeded(1e9, 10.0) is None


@pytest.mark.parametrize("kw, words", [({"time_budget_s": -1}, "time_budget_s"),
                                       ({"gain_ratio": 1.0}, "stop_gain_ratio"),
                                       ({"patience": 0}, "stop_patience"),
                                       ({"patience": 1.5}, "stop_patience")])
def test_bad_values_name_the_key(kw, words):
    with pytest.raises(ValueError, match=words):
        EarlyStop(**kw)


def test_run_section_carries_the_budgets_into_the_loop_options():
    from blightscout.config import load_config
    from blightscout.config_loader import ConfigError
    from pipeline.inspection import options_from_run

    cfg = load_config(None, {"run": {"time_budget_s": 45.0, "stop_gain_ratio": 0.35, "stop_patience": 3}})
    opts = options_from_run(cfg.run, None, simulated=True)
    assert opts.early_stop == EarlyStop(45.0, 0.35, 3)
    with pytest.raises(ConfigError, match=r"\[run\]: stop_gain_ratio"):
        load_config(None, {"run": {"stop_gain_ratio": -0.1}})
