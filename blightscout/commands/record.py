"""`blightscout record OUT.mcap`: record the bus (every topic, or include/exclude patterns) until Ctrl-C."""
from __future__ import annotations

import argparse

from blightscout.commands.common import config_from_args
from blightscout.commands.recording import recording_attachments


def run(args: argparse.Namespace) -> int:
    from recorder.recorder_node import record_main

    cfg = config_from_args(args)
    return record_main(args, cfg.bus, cfg.recorder, cfg.to_toml(), attachments=recording_attachments(cfg))
