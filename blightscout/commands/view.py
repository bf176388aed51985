"""`blightscout view [FILE.mcap]`: the Rerun viewer, live from the bus or from a recording."""
from __future__ import annotations

import argparse

from blightscout.commands.common import config_from_args


def run(args: argparse.Namespace) -> int:
    from recorder.viewer import view_main
    from robot_model.urdf import build_urdf

    cfg = config_from_args(args)
    return view_main(args, cfg.bus, urdf_text=None if args.input else build_urdf(cfg.robot))
