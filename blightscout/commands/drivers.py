"""`blightscout drivers`: the drivers node alone, for a multi-process or multi-host setup.

Start it first (with --hub, it listens on [bus] hub); then the pipeline side (another `blightscout` process or
host) connects to the same hub. Ctrl-C / SIGTERM stop the arm, then disconnect every device."""
from __future__ import annotations

import argparse
import contextlib
import signal

from blightscout.commands.common import config_from_args


def run(args: argparse.Namespace) -> int:
    from blightscout.app import build_drivers_node, build_scene
    from robot_model.kinematics import RobotModel

    cfg = config_from_args(args)
    scene = build_scene(cfg)
    with contextlib.ExitStack() as stack:
        node = build_drivers_node(cfg, cfg.bus, scene, RobotModel(cfg.robot), stack,
                                  role="hub" if args.hub else "member")
        for s in (signal.SIGINT, signal.SIGTERM):
            signal.signal(s, lambda *_: node.stop())
        print(f"drivers node ({node.description}) on {cfg.bus.hub} as robot {cfg.bus.robot!r}; Ctrl-C stops",
              flush=True)
        node.run()
        if node.error:
            print(f"drivers node failed: {node.error}")
            return 1
    return 0
