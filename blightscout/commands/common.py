"""Helpers shared by the verbs: loading the config from --config/--set and verb flags."""
from __future__ import annotations

import argparse

from blightscout.config import AppConfig, load_config, parse_override
from blightscout.config_loader import merge


def config_from_args(args: argparse.Namespace, flag_overrides: dict | None = None) -> AppConfig:
    overrides: dict = {}
    for text in getattr(args, "set", []) or []:
        overrides = merge(overrides, parse_override(text))
    if flag_overrides:
        overrides = merge(overrides, flag_overrides)
    return load_config(getattr(args, "config", None), overrides)
