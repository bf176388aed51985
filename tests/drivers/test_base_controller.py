"""The drive-to-pose controller (drivers/base_controller.py) closed around an ideal unicycle in simulated time
(no threads, no clock): it reaches goals ahead, behind and to the side within the tolerances, never commands
over the speed and acceleration limits, and the pre-send check refuses what breaks them."""
from __future__ import annotations

import math

import pytest

from drivers.base import BaseConfig, BasePose, GoalRejected, wrap_angle
from drivers.base_controller import Command, GoalLine, check_command, check_goal, control, limit_command


def _drive(start: BasePose, goal: BasePose, cfg: BaseConfig, steps: int = 4000):
    """Run control -> limit -> check -> unicycle at cfg.period_s; returns (final pose, commands)."""
    dt = cfg.period_s
    line = GoalLine.between(start, goal)
    p, prev, cmds = start, Command(0.0, 0.0, "start"), []
    for _ in range(steps):
        cmd = control(p, goal, line, cfg)
        if cmd.phase == "done":
            return p, cmds
        cmd = limit_command(cmd, prev, dt, cfg)
        check_command(cmd, prev, dt, cfg)
        cmds.append((prev, cmd))
        yaw = p.yaw + 0.5 * cmd.w * dt
        p = BasePose(p.x + cmd.v * dt * math.cos(yaw), p.y + cmd.v * dt * math.sin(yaw),
                     wrap_angle(p.yaw + cmd.w * dt))
        prev = cmd
    raise AssertionError(f"not done after {steps} steps: at {p}, goal {goal}")


@pytest.mark.parametrize("goal", [BasePose(1.5, 0.0, 0.0),           # along the row
                                  BasePose(-0.8, 0.0, 0.0),          # behind: driven backwards
                                  BasePose(0.6, 0.3, 0.4),           # off to the side, another yaw
                                  BasePose(0.0, 0.0, 1.2)])          # turn in place
def test_reaches_goals_within_tolerance_and_limits(goal):
    cfg = BaseConfig(max_linear_mps=0.5, max_linear_accel_mps2=0.5, max_angular_rps=0.5)
    start = BasePose(0.0, 0.0, 0.0)
    final, cmds = _drive(start, goal, cfg)
    line = GoalLine.between(start, goal)
    assert abs(line.remaining(final, goal)) <= cfg.controller.position_tolerance_m
    assert abs(wrap_angle(goal.yaw - final.yaw)) <= cfg.controller.yaw_tolerance_rad
    dt = cfg.period_s
    assert max(abs(c.v) for _, c in cmds) <= cfg.max_linear_mps + 1e-12
    assert max(abs(c.w) for _, c in cmds) <= cfg.max_angular_rps + 1e-12
    assert max(abs(c.v - p.v) for p, c in cmds) <= cfg.max_linear_accel_mps2 * dt + 1e-12
    if goal.x < 0:
        assert all(c.v <= 0 for _, c in cmds)     # reversed along the row, not a half turn
    if goal.x > 1.0:
        assert max(abs(c.v) for _, c in cmds) == pytest.approx(cfg.max_linear_mps)   # cruises at the limit


def test_check_refuses_over_the_limits_and_allows_stop():
    cfg = BaseConfig(max_linear_mps=0.5, max_linear_accel_mps2=0.5)
    dt = cfg.period_s
    z = Command(0.0, 0.0, "x")
    with pytest.raises(GoalRejected, match="max_linear_mps"):
        check_command(Command(0.6, 0.0, "x"), Command(0.6, 0.0, "x"), dt, cfg)
    with pytest.raises(GoalRejected, match="linear acceleration"):
        check_command(Command(0.1, 0.0, "x"), z, dt, cfg)        # 0.1 m/s in one 50 ms step = 2 m/s^2
    with pytest.raises(GoalRejected, match="not finite"):
        check_command(Command(math.nan, 0.0, "x"), z, dt, cfg)
    check_command(z, Command(0.5, 0.5, "x"), dt, cfg)             # stopping is never limited
    with pytest.raises(GoalRejected, match="deadline_s"):
        check_goal(BasePose(1.0, 0.0, 0.0), -1.0)


def test_config_refuses_limits_over_the_husky_controller():
    with pytest.raises(ValueError, match="max_angular_rps"):
        BaseConfig(max_angular_rps=2.0)
    with pytest.raises(ValueError, match="control_rate_hz"):
        BaseConfig(control_rate_hz=2.0)          # the platform stops 0.5 s after the last command
    with pytest.raises(ValueError, match="namespace"):
        BaseConfig(namespace="a200 0000")
    assert BaseConfig(namespace="/a200_0000/").cmd_vel_topic == "/a200_0000/cmd_vel"


def test_a_goal_is_driven_backwards_only_when_it_lies_behind_the_heading():
    """reverse is set for a goal behind the base only: not ahead, not exactly beside it (the tie: the dot of the
    line with the heading is 0), not for a zero-length line."""
    start = BasePose(1.0, 2.0, 0.3)
    c, s = math.cos(0.3), math.sin(0.3)
    ahead = GoalLine.between(start, BasePose(1.0 + c, 2.0 + s, 0.0))
    behind = GoalLine.between(start, BasePose(1.0 - c, 2.0 - s, 0.0))
    beside = GoalLine.between(BasePose(1.0, 2.0, 0.0), BasePose(1.0, 2.5, 0.0))   # the dot is exactly 0
    assert (ahead.reverse, behind.reverse, beside.reverse) == (False, True, False)
    assert GoalLine.between(start, start).reverse is False
    assert behind.heading == pytest.approx(0.3) and ahead.heading == pytest.approx(0.3)


def test_track_steers_with_the_documented_law():
    """In the track phase w = heading_gain * wrap(line heading - atan(cross_gain * cross error) - yaw), with the
    base's own yaw in it (a base turned off the line is steered back by that much)."""
    cfg = BaseConfig()
    k = cfg.controller
    start, goal = BasePose(0.0, 0.0, 0.0), BasePose(3.0, 0.0, 0.0)
    line = GoalLine.between(start, goal)
    pose = BasePose(1.0, 0.04, 0.2)                     # 4 cm left of the line, turned 0.2 rad further left
    cmd = control(pose, goal, line, cfg)
    assert cmd.phase == "track" and cmd.v > 0
    assert cmd.w == pytest.approx(k.heading_gain * wrap_angle(0.0 - math.atan(k.cross_gain * 0.04) - 0.2))
    assert cmd.w == pytest.approx(-0.7948, abs=1e-4)


def test_a_refused_acceleration_names_its_value():
    """The refusal says the acceleration the command asked for, (new - previous) / dt, also from a moving
    start (previous command not zero)."""
    cfg = BaseConfig()
    with pytest.raises(GoalRejected, match=r"^linear acceleration 4\.000 m/s\^2 exceeds max_linear_accel_mps2 0\.5"):
        check_command(Command(0.3, 0.0, "track"), Command(0.1, 0.0, "track"), 0.05, cfg)
    with pytest.raises(GoalRejected, match=r"^angular acceleration 6\.000 rad/s\^2 exceeds max_angular_accel_rps2 1"):
        check_command(Command(0.0, 0.5, "turn"), Command(0.0, 0.2, "turn"), 0.05, cfg)
