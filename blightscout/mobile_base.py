"""The mobile base of a setup, from its [mobile_base] section: none, the SIMULATED Husky, or a Husky A200.

- kind = "none": a fixed base, as in the paper (no base, no interlock).
- kind = "fake": `python -m mocks.fake_husky` starts in a process of its own on a free loopback port (stopped
  with the run), and the real Husky driver drives it over rmw_zenoh (bus.ros2), exactly as it would drive
  the robot, but with its staleness deadlines on a `RunClock` (time this process could run: SIMULATED) and, for
  the cmd_vel drive, in lockstep with the fake (each command advances the SIMULATED plant by one control period).
- kind = "husky": the real driver joins the robot's ROS 2 graph over rmw_zenoh the way [ros2] says (the router
  at tcp/localhost:7447 by default, $ROS_DOMAIN_ID, $ZENOH_CONFIG_OVERRIDE / $ZENOH_SESSION_CONFIG_URI).
"""
from __future__ import annotations

import contextlib
import socket
from typing import Any

from blightscout.config import AppConfig


def _free_loopback_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def build_base(cfg: AppConfig, stack: contextlib.ExitStack) -> Any:
    """The configured base (a drivers.husky_base.HuskyBase, not connected yet: the drivers node connects it),
    or None for kind = "none". A SIMULATED Husky is started on `stack` (stopped when it closes)."""
    bc = cfg.mobile_base
    if bc.kind == "none":
        return None
    from drivers.husky_base import HuskyBase

    if bc.kind == "fake":
        from drivers.run_clock import RunClock
        from mocks.fake_husky import FakeHuskyProcess

        # SIMULATED lockstep (mocks/fake_husky.py): each command advances the plant by one control period, so the
        # same drive ends at the same pose however busy the machine is (same config and seed, same outputs)
        lockstep = bc.period_s if bc.drive == "cmd_vel" and bc.cmd_vel_type == "TwistStamped" else 0.0
        fake = stack.enter_context(FakeHuskyProcess(_free_loopback_endpoint(), bc.namespace, bc.cmd_vel_type,
                                                    bc.fake, lockstep_period_s=lockstep))
        # SIMULATED: the fake's odometry shares this busy machine with the renderer and the map, so the driver's
        # staleness deadlines count only time this process could run (drivers/run_clock.py; a real Husky's
        # driver keeps wall time: docs/base.md, "Deadlines under load")
        base = HuskyBase(bc, fake.driver_ros2(), clock=RunClock(), lockstep=lockstep > 0)
        base.fake = fake   # SIMULATED: tests and the row loop's simulation reach the fake's control through it
        return base
    return HuskyBase(bc, cfg.ros2)
