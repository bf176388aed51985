"""`blightscout <verb>`: the one command-line entry point.

Each verb's options are defined here (so `--help` is complete and fast); its work is done by a function in
`blightscout/commands/<verb>.py`, imported only when that verb runs.
"""
from __future__ import annotations

import argparse
import importlib
import logging
import sys

from blightscout.config_loader import ConfigError

EPILOG = """\
examples:
  blightscout inspect                         simulated inspection of benchmark tree 1 (fake hardware)
  blightscout inspect --planner volumetric --views 10 --tree 3
  blightscout inspect --config field.toml     the real robot: xArm, trigger box, FLIR cameras
  blightscout experiment --runs 2             the paper's experiment (trees 1-5 x 3 planners)
  blightscout doctor --config field.toml      check a field setup before a run
  blightscout info runs/<run>/recording.mcap  what a recording holds
"""


def _config_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", "-c", metavar="FILE.toml",
                   help="setup file (default: the embedded simulation default); see blightscout/configs/")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override one config value, e.g. --set mapping.resolution_m=0.02 (repeatable)")


def _board_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--squares", default="8x11", help="ChArUco squares (cols x rows)")
    p.add_argument("--square-mm", type=float, default=25.0, help="printed square size (measure it!)")
    p.add_argument("--marker-mm", type=float, default=18.0, help="printed ArUco marker size inside a square")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="blightscout",
        description="Active perception for fire blight: drive the xArm6 + flash stereo rig, map symptoms on a "
                    "tree, record everything. Without hardware, fake devices and a simulated orchard stand in.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = ap.add_subparsers(dest="verb", metavar="VERB")

    p = sub.add_parser("inspect", help="run the perception-action loop (default: simulated tree 1, semantic NBV)",
                       description="Move to the start pose, capture, integrate, plan, move... until the view "
                                   "budget, the planner's stop rule or Ctrl-C. Writes a run directory.")
    _config_args(p)
    p.add_argument("--planner", choices=["baseline", "volumetric", "semantic"], help="viewpoint planner")
    p.add_argument("--views", type=int, metavar="N", help="view budget (viewpoint 0 is the start pose)")
    p.add_argument("--tree", type=int, metavar="N", help="simulated benchmark tree 1-5, or 0 for a random tree")
    p.add_argument("--seed", type=int, help="random tree seed (with --tree 0) and run seed")
    p.add_argument("--out", metavar="DIR", help="parent directory of the run directory (default runs/)")
    p.add_argument("--name", help="run name (the run directory is <timestamp>-<name>)")
    p.add_argument("--dry-run", action="store_true", help="plan and show each viewpoint, move nothing")
    p.add_argument("--speed-scale", type=float, metavar="S", help="scale arm speed limits, 0 < S <= 1")
    p.add_argument("--resume", metavar="RUN_DIR", help="continue a stopped run from its saved map")
    p.add_argument("--rerun", action="store_true", help="also write a Rerun recording (viewer.rrd)")
    p.add_argument("--no-record", action="store_true", help="do not write recording.mcap")

    p = sub.add_parser("drivers", help="run the drivers node alone (arm, trigger board, cameras) on the bus")
    _config_args(p)
    p.add_argument("--hub", action="store_true", help="listen on the bus hub endpoint (first process to start)")

    p = sub.add_parser("record", help="record bus topics to MCAP")
    _config_args(p)
    p.add_argument("output", metavar="OUT.mcap")
    p.add_argument("--include", action="append", default=[], metavar="PATTERN", help="topic key patterns")
    p.add_argument("--exclude", action="append", default=[], metavar="PATTERN")
    p.add_argument("--compression", choices=["none", "lz4", "zstd"], default=None)
    p.add_argument("--jpeg", action="store_true", help="re-encode RGB images as JPEG (lossy; off by default)")
    p.add_argument("--split-size-mb", type=float)
    p.add_argument("--split-duration-s", type=float)
    p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds (default: until Ctrl-C)")

    p = sub.add_parser("replay", help="publish a recording back onto the bus")
    _config_args(p)
    p.add_argument("input", metavar="FILE.mcap")
    p.add_argument("--rate", type=float, default=1.0, help="playback speed factor (0 = as fast as possible)")
    p.add_argument("--start", type=float, metavar="S", help="start at S seconds into the recording")
    p.add_argument("--end", type=float, metavar="S", help="stop at S seconds into the recording")
    p.add_argument("--loop", action="store_true")
    p.add_argument("--topics", action="append", default=[], metavar="PATTERN", help="only keys matching these")
    p.add_argument("--exclude", action="append", default=[], metavar="PATTERN", help="skip keys matching these")
    p.add_argument("--remap", action="append", default=[], metavar="FROM=TO", help="rename topics on the way out")
    p.add_argument("--robot", default="", help="publish as this robot name (default: the recorded one)")
    p.add_argument("--answer-queries", action="store_true",
                   help="also answer camera/capture and arm/goal from the recording (re-run the pipeline on it)")

    p = sub.add_parser("recover", help="salvage a truncated or killed recording into a valid file")
    p.add_argument("input", metavar="IN.mcap")
    p.add_argument("output", metavar="OUT.mcap")

    p = sub.add_parser("info", help="topics, schemas, counts, rates, duration and gaps of a recording")
    p.add_argument("input", metavar="FILE.mcap")

    p = sub.add_parser("view", help="the Rerun viewer, live from the bus or from a recording")
    _config_args(p)
    p.add_argument("input", nargs="?", metavar="FILE.mcap", help="a recording (default: live from the bus)")
    p.add_argument("--save", metavar="FILE.rrd", help="write a Rerun recording instead of/as well as showing")
    p.add_argument("--web", action="store_true", help="serve the web viewer on 127.0.0.1")
    p.add_argument("--duration", type=float, metavar="S", help="live: stop after S seconds")

    p = sub.add_parser("calib", help="calibration: boards, stereo, hand-eye, ArUco ground truth")
    csub = p.add_subparsers(dest="calib_verb", metavar="STEP")
    c = csub.add_parser("board", help="print a ChArUco board and an ArUco marker sheet")
    c.add_argument("--out", required=True, metavar="DIR")
    _board_args(c)
    c.add_argument("--dpi", type=int, default=300)
    c = csub.add_parser("stereo", help="stereo intrinsics/extrinsics from image pairs, a recording, or 'live' "
                                       "(through a running drivers node)")
    c.add_argument("input", metavar="DIR_OR_MCAP_OR_live")
    c.add_argument("--out", required=True, metavar="DIR")
    _board_args(c)
    c = csub.add_parser("handeye", help="camera-on-flange transform from arm poses and board views, or 'live' "
                                        "(drives the arm through a safe pose set)")
    c.add_argument("input", metavar="DIR_OR_MCAP_OR_live")
    c.add_argument("--out", required=True, metavar="FILE.toml")
    _board_args(c)
    c = csub.add_parser("markers", help="triangulate ArUco markers into the paper's GT YAML")
    c.add_argument("input", metavar="DIR_OR_MCAP")
    c.add_argument("--out", required=True, metavar="GT.yaml")
    c.add_argument("--marker-mm", type=float, default=50.0)
    for c in csub.choices.values():
        _config_args(c)

    p = sub.add_parser("experiment", help="the paper's experiment: trees x planners x runs, tables and figures")
    _config_args(p)
    p.add_argument("--trees", default="1,2,3,4,5", help="comma-separated benchmark trees (0 = random seeds)")
    p.add_argument("--planners", default="baseline,volumetric,semantic")
    p.add_argument("--runs", type=int, default=10, help="runs per tree and planner")
    p.add_argument("--views", type=int, default=30)
    p.add_argument("--out", default="runs/experiment", metavar="DIR")
    p.add_argument("--jobs", type=int, default=0, help="parallel processes (default: cores)")

    p = sub.add_parser("workspace", help="the reachability map: build / show")
    wsub = p.add_subparsers(dest="workspace_verb", metavar="STEP")
    w = wsub.add_parser("build", help="sample collision-free configurations into the reachability map")
    _config_args(w)
    w.add_argument("--samples", type=int, default=1_000_000)
    w.add_argument("--out", metavar="FILE.npz", help="default: the cache path for these parameters")
    w = wsub.add_parser("info", help="what a reachability map holds")
    w.add_argument("input", metavar="FILE.npz")

    p = sub.add_parser("sim", help="the simulated orchard: export trees, render stereo pairs")
    ssub = p.add_subparsers(dest="sim_verb", metavar="STEP")
    s = ssub.add_parser("tree", help="export a tree (mesh, GT YAML, ROI) and a preview image")
    s.add_argument("--tree", type=int, default=0, help="benchmark tree 1-5, or 0 for a random tree by --seed")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--out", required=True, metavar="DIR")
    s = ssub.add_parser("render", help="render a stereo pair from a joint configuration")
    s.add_argument("--tree", type=int, default=1)
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--joints-deg", default="0,-45,-45,0,0,90", help="six joint angles in degrees")
    s.add_argument("--size", default="1440x1080", help="WxH")
    s.add_argument("--out", required=True, metavar="DIR")

    p = sub.add_parser("doctor", help="check a setup before a run: arm, trigger board, cameras, calibration, disk")
    _config_args(p)
    return ap


# verb -> (module in blightscout.commands, what is missing if the module cannot be imported)
COMMANDS = {
    "inspect": "inspect", "drivers": "drivers", "record": "record", "replay": "replay", "recover": "recover",
    "info": "info", "view": "view", "calib": "calib", "experiment": "experiment", "workspace": "workspace",
    "sim": "sim", "doctor": "doctor",
}


def main(argv: list[str] | None = None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    if not args.verb:
        ap.print_help()
        return 2
    try:
        module = importlib.import_module(f"blightscout.commands.{COMMANDS[args.verb]}")
    except ModuleNotFoundError as e:
        if e.name and e.name.startswith("blightscout.commands"):
            print(f"blightscout {args.verb}: not built yet", file=sys.stderr)
            return 2
        raise
    try:
        return int(module.run(args) or 0)
    except ConfigError as e:
        print(f"config error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
