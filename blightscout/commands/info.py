"""`blightscout info FILE.mcap`: topics, schemas, counts, rates, duration and gaps."""
from __future__ import annotations

import argparse


def run(args: argparse.Namespace) -> int:
    from recorder.info import info_main

    return info_main([args.input])
