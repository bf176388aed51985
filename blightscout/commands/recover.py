"""`blightscout recover IN.mcap OUT.mcap`: salvage a truncated or killed recording."""
from __future__ import annotations

import argparse


def run(args: argparse.Namespace) -> int:
    from recorder.recover import recover_main

    return recover_main([args.input, args.output])
