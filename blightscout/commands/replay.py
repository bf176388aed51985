"""`blightscout replay FILE.mcap`: publish a recording back onto the bus, as if the drivers were there."""
from __future__ import annotations

import argparse

from blightscout.commands.common import config_from_args


def run(args: argparse.Namespace) -> int:
    from recorder.replay import replay_main

    cfg = config_from_args(args)
    return replay_main(args, cfg.bus)
