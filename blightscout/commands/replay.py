"""`blightscout replay FILE.mcap`: publish a recording back onto the bus, as if the drivers were there;
with --serve, stand in for the drivers node (recorder/replay_serve.py)."""
from __future__ import annotations

import argparse

from blightscout.commands.common import config_from_args


def run(args: argparse.Namespace) -> int:
    cfg = config_from_args(args)
    if getattr(args, "serve", False):
        from recorder.replay_serve import ServeOptions, serve_main

        return serve_main(args.input, cfg.bus, ServeOptions(robot=getattr(args, "robot", "") or ""))
    from recorder.replay import replay_main

    return replay_main(args, cfg.bus)
