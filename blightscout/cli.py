"""`blightscout <verb>`: the one command-line entry point.

Each verb's options are defined here (so `--help` is complete and fast); its work is done by a function in
`blightscout/commands/<verb>.py`, imported only when that verb runs.
"""
from __future__ import annotations

import argparse
import importlib
import logging
import os
import select
import sys
import traceback
from typing import Any

from blightscout.errors import EXIT_FAILED, context_of, error_line

EPILOG = """\
examples:
  # simulated inspection of benchmark tree 1 (fake hardware)
  blightscout inspect
  blightscout inspect --planner volumetric --views 10 --tree 3
  # the real robot: xArm, trigger box, FLIR cameras
  blightscout inspect --config field.toml
  # the paper's experiment: trees 1-5 x baseline, volumetric, semantic
  # (our informative planner runs only when --planners names it)
  blightscout experiment --runs 2
  # check a field setup before a run
  blightscout doctor --config field.toml
  # what a recording holds
  blightscout info runs/<run>/recording.mcap
"""


class _HelpFormatter(argparse.HelpFormatter):
    """Wraps descriptions to the terminal; keeps "examples:" epilogs exactly as written."""

    def _fill_text(self, text: str, width: int, indent: str) -> str:
        if text.startswith("examples:"):
            return "".join(indent + line for line in text.splitlines(keepends=True))
        return super()._fill_text(text, width, indent)


def _verb(sub: Any, name: str, help: str, description: str, examples: str) -> argparse.ArgumentParser:
    """One verb's parser: its one-line help, a description and an "examples:" epilog (lines under 80 columns)."""
    return sub.add_parser(name, help=help, description=description, epilog="examples:\n" + examples,
                          formatter_class=_HelpFormatter)


def _config_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", "-c", metavar="FILE.toml",
                   help="setup file (default: the embedded simulation default); see blightscout/configs/")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override one config value, e.g. --set mapping.resolution_m=0.02 "
                        "(repeatable; default: none)")


def _ros2_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--ros2", action="store_true",
                   help="also publish the live run as a ROS 2 node over rmw_zenoh ([ros2]: router, ROS_DOMAIN_ID, "
                        "topics): /joint_states, /tf, /tf_static, /robot_description, camera images and info, "
                        "the map, symptoms, views (default: [ros2] enabled, off)")


def _board_args(p: argparse.ArgumentParser) -> None:
    # defaults of None fall back to the setup's [calib.board] (calib.config.BoardOptions), then to these
    p.add_argument("--squares", help="ChArUco squares, cols x rows (default: [calib.board], 8x11)")
    p.add_argument("--square-mm", type=float, help="printed square size in mm, measure it! (default: 25)")
    p.add_argument("--marker-mm", type=float,
                   help="printed ArUco marker size inside a square in mm (default: 18)")
    p.add_argument("--dictionary", metavar="DICT",
                   help="the board's ArUco dictionary, any OpenCV predefined one, e.g. DICT_5X5_100, "
                        "DICT_6X6_250, DICT_APRILTAG_36h11 (default: DICT_4X4_50)")
    p.add_argument("--legacy-pattern", action="store_true", default=None,
                   help="a board made by OpenCV <= 4.5 (other chessboard pattern when the row count is even; "
                        "default: off)")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="blightscout",
        description="Active perception for fire blight: drive the xArm6 + flash stereo rig, map symptoms on a "
                    "tree, record everything. Without hardware, fake devices and a simulated orchard stand in.",
        epilog=EPILOG, formatter_class=_HelpFormatter)
    ap.add_argument("-v", "--verbose", action="store_true", help="debug logging (default: warnings only)")
    sub = ap.add_subparsers(dest="verb", metavar="VERB")

    p = _verb(sub, "inspect", "run the perception-action loop (default: simulated tree 1, semantic NBV)",
              "Move to the start pose, capture, integrate, plan, move... until the view budget, the planner's "
              "stop rule or Ctrl-C. Writes a run directory runs/<timestamp>-<name>/ with report.html, "
              "symptoms.csv/.json, metrics.csv, the map and recording.mcap. Defaults come from the config "
              "([run], [sim]); the flags override them.", """\
  # simulated tree 1, semantic planner, 30 viewpoints
  blightscout inspect
  blightscout inspect --planner volumetric --views 10 --tree 3
  # a trained detector network instead of the simulated oracle
  blightscout inspect --model models/symptoms.onnx
  # print and save the planned views, move nothing
  blightscout inspect --dry-run --views 5
  blightscout inspect --config field.toml --speed-scale 0.5
  blightscout inspect --resume runs/20260101-120000-inspect
""")
    _config_args(p)
    p.add_argument("--planner", choices=["baseline", "volumetric", "semantic", "informative"],
                   help="viewpoint planner (default: [run] planner, semantic)")
    p.add_argument("--views", type=int, metavar="N",
                   help="view budget, viewpoint 0 is the start pose (default: [run] viewpoints, 30)")
    p.add_argument("--tree", type=int, metavar="N",
                   help="simulated benchmark tree 1-5, or 0 for a random tree (default: [sim] tree, 1)")
    p.add_argument("--seed", type=int, help="random tree seed (with --tree 0) and run seed (default: 0)")
    p.add_argument("--detector", choices=["oracle", "model", "none"],
                   help="what finds symptoms (default: [perception] detector, oracle). oracle: the SIMULATED "
                        "renderer-truth detector; model: the ONNX YOLO-seg network of --model / "
                        "[perception.yolo] model_path; none: no detector, every pixel background (mapping only)")
    p.add_argument("--model", metavar="FILE.onnx",
                   help="the detector network (implies --detector model; default: [perception.yolo] model_path)")
    p.add_argument("--out", metavar="DIR", help="parent directory of the run directory (default: runs/)")
    p.add_argument("--name", help="run name; the run directory is <timestamp>-<name> (default: inspect)")
    p.add_argument("--dry-run", action="store_true",
                   help="capture once, plan every viewpoint, check each trajectory, move nothing; prints the "
                        "planned views and writes them to planned_views.csv (default: off)")
    p.add_argument("--speed-scale", type=float, metavar="S", help="scale arm speed limits, 0 < S <= 1 (default: 1)")
    p.add_argument("--resume", metavar="RUN_DIR",
                   help="continue a stopped run from its saved map (default: start a new run)")
    p.add_argument("--rerun", action="store_true", help="also write a Rerun recording, viewer.rrd (default: off)")
    p.add_argument("--no-record", action="store_true", help="do not write recording.mcap (default: record)")
    p.add_argument("--drivers", choices=["start", "attach"],
                   help="start: run the drivers of [drivers] in this process; attach: use drivers already on "
                        "[bus] hub (blightscout drivers / replay --serve), fail in [run] attach_timeout_s if none "
                        "answer (default: [run] drivers, start)")
    _ros2_arg(p)

    from blightscout.commands.row import add_parser as _row_parser

    _row_parser(sub, _verb, _config_args)

    p = _verb(sub, "drivers", "run the drivers node alone (arm, trigger board, cameras) on the bus",
              "The devices of the config (real or fake) as one node on the bus, for setups where the pipeline, "
              "recorder or viewer run in other processes or on other hosts. Runs until Ctrl-C.", """\
  # on the robot: the first process, listens on [bus] hub
  blightscout drivers --config field.toml --hub
  # fake devices and the simulated tree
  blightscout drivers
""")
    _config_args(p)
    p.add_argument("--hub", action="store_true",
                   help="must be the bus hub (fail if [bus] hub is taken); default: hub if free, else join it")
    _ros2_arg(p)

    p = _verb(sub, "record", "record bus topics to MCAP",
              "Record every bus topic (or the ones matching --include and not --exclude) with its schema until "
              "Ctrl-C or --duration. Defaults come from the [recorder] section.", """\
  # everything, until Ctrl-C
  blightscout record run.mcap
  blightscout record cams.mcap --include '*/camera/*' --duration 60
  blightscout record long.mcap --split-size-mb 2048 --compression lz4
""")
    _config_args(p)
    p.add_argument("output", metavar="OUT.mcap", help="the recording to write")
    p.add_argument("--include", action="append", default=[], metavar="PATTERN",
                   help="record only topic keys matching this pattern (repeatable; default: all topics)")
    p.add_argument("--exclude", action="append", default=[], metavar="PATTERN",
                   help="skip topic keys matching this pattern (repeatable; default: none)")
    p.add_argument("--compression", choices=["none", "lz4", "zstd"], default=None,
                   help="chunk compression (default: [recorder] compression, zstd)")
    p.add_argument("--jpeg", action="store_true", help="re-encode RGB images as JPEG, lossy (default: off)")
    p.add_argument("--split-size-mb", type=float, metavar="MB",
                   help="start a new file after MB megabytes (default: [recorder] split_size_mb, 0 = never)")
    p.add_argument("--split-duration-s", type=float, metavar="S",
                   help="start a new file after S seconds of log time "
                        "(default: [recorder] split_duration_s, 0 = never)")
    p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds (default: until Ctrl-C)")

    p = _verb(sub, "replay", "publish a recording back onto the bus",
              "Publish a recording's messages on the bus with their original timing (scaled by --rate), so "
              "viewers, the recorder or the pipeline see them as if the robot were there.", """\
  # once, in real time
  blightscout replay run.mcap
  blightscout replay run.mcap --rate 0 --topics '*/camera/stereo'
  # also serve captures and goals: re-run the pipeline on the recording
  blightscout replay run.mcap --answer-queries
""")
    _config_args(p)
    p.add_argument("input", metavar="FILE.mcap", help="the recording to publish")
    p.add_argument("--rate", type=float, default=1.0,
                   help="playback speed factor, 0 = as fast as possible (default: 1)")
    p.add_argument("--start", type=float, metavar="S", help="start at S seconds into the recording (default: 0)")
    p.add_argument("--end", type=float, metavar="S", help="stop at S seconds into the recording (default: its end)")
    p.add_argument("--loop", action="store_true",
                   help="start again after the end, until Ctrl-C (default: play once)")
    p.add_argument("--topics", action="append", default=[], metavar="PATTERN",
                   help="only keys matching this pattern (repeatable; default: all)")
    p.add_argument("--exclude", action="append", default=[], metavar="PATTERN",
                   help="skip keys matching this pattern (repeatable; default: none)")
    p.add_argument("--remap", action="append", default=[], metavar="FROM=TO",
                   help="rename topics on the way out (repeatable; default: none)")
    p.add_argument("--robot", default="", help="publish as this robot name (default: the recorded one)")
    p.add_argument("--serve", action="store_true",
                   help="stand in for the drivers: answer arm goals (the nearest recorded view) and capture "
                        "requests (its recorded capture) until Ctrl-C, so `inspect --drivers attach` runs the "
                        "loop on the recording (default: off)")
    p.add_argument("--answer-queries", action="store_true",
                   help="also answer camera/capture and arm/goal from the recording, to re-run the pipeline on "
                        "it (default: off)")
    _ros2_arg(p)

    p = _verb(sub, "recover", "salvage a truncated or killed recording into a valid file",
              "Read every complete chunk and message of a recording whose writer was killed and write them to "
              "a new, indexed file. The input is never modified.", """\
  blightscout recover runs/<run>/recording.mcap salvaged.mcap
""")
    p.add_argument("input", metavar="IN.mcap", help="the damaged recording (read only)")
    p.add_argument("output", metavar="OUT.mcap", help="the salvaged recording to write")

    p = _verb(sub, "info", "topics, schemas, counts, rates, duration and gaps of a recording",
              "Summarise a recording: its topics with schema, message count and rate, its duration, gaps and "
              "attachments.", """\
  blightscout info runs/<run>/recording.mcap
""")
    p.add_argument("input", metavar="FILE.mcap", help="the recording")

    p = _verb(sub, "export", "a recording as a ROS 2 bag (rosbag2, MCAP, CDR), without ROS",
              "Write a rosbag2 directory (metadata.yaml + MCAP with ros2msg schemas and CDR) from a recording: "
              "camera images and camera_info, /joint_states, /tf and /tf_static, /robot_description, point "
              "clouds, symptom markers and planned views. `ros2 bag play OUT_DIR` replays it.", """\
  blightscout export runs/<run>/recording.mcap run_bag
""")
    p.add_argument("--ros2", action="store_true",
                   help="write a ROS 2 bag: the default and only format (accepted, not needed)")
    p.add_argument("input", metavar="IN.mcap", help="the recording (file, split series or run directory)")
    p.add_argument("output", metavar="OUT_DIR", help="the bag directory to create (must not exist or be empty)")

    p = _verb(sub, "view", "the Rerun viewer, live from the bus or from a recording",
              "Show the arm, the camera images, detections, clouds and the map in Rerun, live from the bus or "
              "from a recording; on a headless machine save a .rrd or serve the web viewer on 127.0.0.1.", """\
  blightscout view runs/<run>/recording.mcap --save run.rrd
  # live from the bus, web viewer on 127.0.0.1
  blightscout view --web
""")
    _config_args(p)
    p.add_argument("input", nargs="?", metavar="FILE.mcap", help="a recording (default: live from the bus)")
    p.add_argument("--save", metavar="FILE.rrd",
                   help="write a Rerun recording instead of/as well as showing (default: show only)")
    p.add_argument("--web", action="store_true", help="serve the web viewer on 127.0.0.1 (default: native viewer)")
    p.add_argument("--duration", type=float, metavar="S", help="live: stop after S seconds (default: until Ctrl-C)")

    p = _verb(sub, "calib", "calibration: boards, stereo, hand-eye, ArUco ground truth",
              "Calibration steps, in order: print a board, calibrate the stereo pair, the hand-eye transform, "
              "then triangulate the ArUco markers of the ground truth.", """\
  blightscout calib board --out boards/
  blightscout calib stereo pairs/ --out calib/
  blightscout calib handeye live --out handeye.toml --config field.toml
  blightscout calib markers survey.mcap --out gt.yaml
""")
    csub = p.add_subparsers(dest="calib_verb", metavar="STEP")
    c = _verb(csub, "board", "print a ChArUco board and an ArUco marker sheet",
              "Write the calibration board and the ground-truth marker sheet as printable files.", """\
  blightscout calib board --out boards/ --square-mm 25 --marker-mm 18
  blightscout calib board --out boards/ --dictionary DICT_5X5_100 --page A3
""")
    c.add_argument("--out", required=True, metavar="DIR", help="directory for the printable files (required)")
    _board_args(c)
    c.add_argument("--dpi", type=int, default=300, help="resolution of the PNG files; the PDF is vector (default: 300)")
    c.add_argument("--page", default="A4", help="page: A4, Letter, A3 or fit (board plus margins); the board is "
                                                "checked to fit (default: A4)")
    c = _verb(csub, "stereo", "stereo intrinsics/extrinsics from image pairs, a recording, or 'live' "
                              "(through a running drivers node)",
              "Detect the ChArUco board in left/right pairs and calibrate both cameras and their extrinsics; "
              "writes ROS camera_info YAML files.", """\
  # a folder of left_<key>.png / right_<key>.png pairs
  blightscout calib stereo pairs/ --out calib/
  blightscout calib stereo pairs/ --out calib/ --dictionary DICT_5X5_100
  blightscout calib stereo board.mcap --out calib/
  blightscout calib stereo live --out calib/ --config field.toml
""")
    c.add_argument("input", metavar="DIR_OR_MCAP_OR_live", help="image pairs, a recording, or live")
    c.add_argument("--out", required=True, metavar="DIR", help="directory for the calibration files (required)")
    _board_args(c)
    c = _verb(csub, "handeye", "camera-on-flange transform from arm poses and board views, or 'live' "
                               "(drives the arm through a safe pose set)",
              "Solve the camera-on-flange transform from board views taken at known arm poses. A quality gate "
              "checks every view's residuals before anything is written and names the views whose joint state "
              "does not belong to their image; --force writes a failed result anyway, marked FORCED.", """\
  blightscout calib handeye handeye.mcap --out handeye.toml
  blightscout calib handeye live --out handeye.toml --config field.toml
""")
    c.add_argument("input", metavar="DIR_OR_MCAP_OR_live", help="poses and images, a recording, or live")
    c.add_argument("--out", required=True, metavar="FILE.toml", help="the hand-eye result to write (required)")
    _board_args(c)
    c.add_argument("--force", action="store_true",
                   help="write the mount even if the quality gate fails, marked FORCED (default: refuse)")
    c = _verb(csub, "markers", "triangulate ArUco markers into the paper's GT YAML",
              "Triangulate the ArUco markers placed next to symptoms into a ground-truth file. Marker classes: "
              "an id below --crook-ids-below (default 6) is a shepherd's crook (class 0), any other id a canker "
              "(class 1), unless --class ID=CLASS, --classes-from GT (or [calib.markers] class_overrides) says "
              "otherwise; the paper's trees number crooks first: below 4 (tree 1), 6 (trees 2, 3, 5), 8 (tree 4), "
              "7 (lab tree). The map as applied is printed and written in the file's header.", """\
  blightscout calib markers survey.mcap --out gt.yaml
  blightscout calib markers survey/ --out gt.yaml --classes-from sim_tree_4_gt
""")
    c.add_argument("input", metavar="DIR_OR_MCAP", help="stereo pairs with arm poses, or a recording")
    c.add_argument("--out", required=True, metavar="GT.yaml", help="the ground-truth file to write (required)")
    c.add_argument("--marker-mm", type=float, default=50.0, help="printed marker size in mm (default: 50)")
    c.add_argument("--dictionary", metavar="DICT", help="the markers' ArUco dictionary (default: DICT_4X4_50)")
    c.add_argument("--crook-ids-below", type=int, metavar="N",
                   help="ids below N are shepherd's crooks, the others cankers (default: 6)")
    c.add_argument("--class", dest="classes", action="append", default=[], metavar="ID=CLASS",
                   help="class of one id: 0/shepherds_crook or 1/canker, repeatable (default: the rule)")
    c.add_argument("--classes-from", metavar="GT",
                   help="take each id's class from a GT file, or a bundled one: sim_tree_1_gt .. sim_tree_5_gt, "
                        "aruco_gt_points_lab (default: the rule)")
    c.add_argument("--min-sightings", type=int, metavar="N",
                   help="markers seen in fewer captures are listed as unconfirmed, not written (default: 2)")
    for c in csub.choices.values():
        _config_args(c)

    p = _verb(sub, "experiment", "the paper's experiment: trees x planners x runs, tables and figures",
              "The paper's simulated experiment. By default 150 runs: 5 benchmark trees x the paper's 3 planners "
              "(baseline, volumetric, semantic; our informative one only when --planners names it) x 10 runs, "
              "30 viewpoints each, in parallel processes; then the table and the F1/coverage figures. It "
              "resumes: run the same command again and finished runs are kept, unfinished ones start over.",
              """\
  # 150 runs: 5 trees x 3 planners x 10
  blightscout experiment
  blightscout experiment --runs 2 --trees 1,2 --views 10
  blightscout experiment --planners semantic --jobs 2 --out runs/semantic-only
  # held-out random trees: seeds 100-109 of tree 0
  blightscout experiment --trees 0 --first-seed 100 --runs 10
  blightscout experiment --backend ray --address ray-head:6379
  # the report of an existing experiment directory again, running nothing
  blightscout experiment --report-only --out runs/experiment
  # rows instead of single trees: 3 seeds x a row of 5 trees, with the information stop
  blightscout experiment --row 5 --runs 3 --set run.stop_gain_ratio=0.35
  blightscout experiment --report-only --out runs/exp --trees 0 --first-seed 100
""")
    _config_args(p)
    # --trees/--planners/--runs/--first-seed: None = not given (with --report-only: no filter)
    p.add_argument("--trees", default=None,
                   help="comma-separated benchmark trees, 0 = random trees by seed (default: 1,2,3,4,5; "
                        "with --report-only: all found)")
    p.add_argument("--planners", default=None,
                   help="comma-separated planners (default: baseline,volumetric,semantic; with --report-only: "
                        "all found)")
    p.add_argument("--runs", type=int, default=None, help="runs per tree and planner (default: 10)")
    p.add_argument("--first-seed", type=int, default=None, metavar="S",
                   help="run seeds S .. S+runs-1, e.g. random trees no one tuned on; with --report-only: only "
                        "those seeds, if given (default: 0)")
    p.add_argument("--views", type=int, default=None,
                   help="viewpoints per run (default: 30; with --report-only: the runs' own budget)")
    p.add_argument("--out", default="runs/experiment", metavar="DIR",
                   help="experiment directory; rerunning with the same one resumes (default: runs/experiment)")
    p.add_argument("--jobs", type=int, default=0,
                   help="parallel runs: processes, or a local Ray's CPUs (default: 0 = one per core)")
    p.add_argument("--backend", choices=("process", "ray"), default="process",
                   help="process: a process pool on this host; ray: Ray tasks, a local Ray or --address "
                        "(pip install 'blightscout[ray]') (default: process)")
    p.add_argument("--address", metavar="HOST:PORT",
                   help="with --backend ray: join this Ray cluster ('auto': the local one) instead of "
                        "starting a local Ray (default: start one)")
    p.add_argument("--report-only", action="store_true",
                   help="run nothing: write the table, experiment_summary.json and the figures of the run "
                        "directories under --out; --trees/--planners/--first-seed/--runs, where given, pick "
                        "which (default: off)")
    p.add_argument("--row", type=int, nargs="?", const=5, default=None, metavar="N",
                   help="each run is a SIMULATED row of N trees (`blightscout row`; N defaults to 5), --views "
                        "views per tree; --trees is not used; the report adds trees per hour, views per tree and "
                        "the row map's per-tree F1 (row_summary.md) (default: single-tree runs)")
    p.add_argument("--reference", metavar="PLANNER",
                   help="the planner the others are paired against per (tree, seed) (default: the best of "
                        "baseline/volumetric/semantic by mean F1)")

    p = _verb(sub, "workspace", "the reachability map: build / info; prepare (the first run's cost, ahead)",
              "The reachability map the planners use to skip unreachable viewpoints. `inspect` builds it on "
              "first use and caches it under ~/.cache/blightscout (or $BLIGHTSCOUT_CACHE_DIR).", """\
  # build it now into the cache
  blightscout workspace build
  blightscout workspace build --samples 200000 --out reach.npz
  blightscout workspace info ~/.cache/blightscout/reachability_<hash>.npz
  blightscout workspace prepare
""")
    wsub = p.add_subparsers(dest="workspace_verb", metavar="STEP")
    w = _verb(wsub, "build", "sample collision-free configurations into the reachability map",
              "Sample joint configurations, keep the collision-free ones inside the workspace box, and store "
              "camera positions and optical axes.", """\
  blightscout workspace build --samples 1000000
""")
    _config_args(w)
    w.add_argument("--samples", type=int, default=1_000_000, help="configurations to sample (default: 1000000)")
    w.add_argument("--out", metavar="FILE.npz",
                   help="where to write it (default: the cache path for these parameters)")
    w = _verb(wsub, "info", "what a reachability map holds", "Load a reachability map and describe it.", """\
  blightscout workspace info reach.npz
""")
    w.add_argument("input", metavar="FILE.npz", help="a reachability map")
    w = _verb(wsub, "prepare", "pay the first run's one-time cost now: reachability map and compiled kernels",
              "Build the reachability map for the config (when not cached) and compile the run's numba kernels "
              "into their cache (robot_model/kernel_cache.py: shared by every checkout and install of the same "
              "sources), so the first `inspect` starts at once. Say what is compiled, one line per group.", """\
  # after `pip install .`, before the first run (a fresh clone or a new machine)
  blightscout workspace prepare
  blightscout workspace prepare --config field.toml
""")
    _config_args(w)

    p = _verb(sub, "sim", "the simulated orchard: export trees, render stereo pairs",
              "The simulated orchard that stands in for a real tree: export a tree, render what the cameras "
              "would see from a joint configuration.", """\
  blightscout sim tree --tree 1 --out tree1/
  blightscout sim render --tree 2 --joints-deg 0,-45,-45,0,0,90 --out pair/
""")
    ssub = p.add_subparsers(dest="sim_verb", metavar="STEP")
    s = _verb(ssub, "tree", "export a tree (mesh, GT YAML, ROI) and a preview image",
              "Export a SIMULATED tree: mesh, ground-truth YAML, ROI box and a preview image.", """\
  blightscout sim tree --tree 3 --out tree3/
  blightscout sim tree --tree 0 --seed 7 --out random7/
""")
    s.add_argument("--tree", type=int, default=0,
                   help="benchmark tree 1-5, or 0 for a random tree by --seed (default: 0)")
    s.add_argument("--seed", type=int, default=0, help="random tree seed (default: 0)")
    s.add_argument("--out", required=True, metavar="DIR", help="output directory (required)")
    s = _verb(ssub, "render", "render a stereo pair from a joint configuration",
              "Render the SIMULATED stereo pair the cameras would take at the given joint angles.", """\
  blightscout sim render --joints-deg 0,-45,-45,0,0,90 --size 720x540 --out p/
""")
    s.add_argument("--tree", type=int, default=1, help="benchmark tree 1-5, or 0 for a random tree (default: 1)")
    s.add_argument("--seed", type=int, default=0, help="random tree seed with --tree 0 (default: 0)")
    s.add_argument("--joints-deg", default="0,-45,-45,0,0,90",
                   help="six joint angles in degrees (default: 0,-45,-45,0,0,90, the start pose)")
    s.add_argument("--size", default="1440x1080", help="image size WxH (default: 1440x1080)")
    s.add_argument("--out", required=True, metavar="DIR", help="output directory (required)")
    s = _verb(ssub, "dataset", "render a YOLO-seg training set of random trees (train + held-out val)",
              "Render SIMULATED views of random trees (seeds >= 100: never the benchmark trees or the "
              "experiments' seeds), rectified at the processing resolution, with the renderer's instance "
              "masks as YOLO-seg polygon labels: images/, labels/, masks/, meta/, data.yaml. The val split "
              "uses other trees. Same options, same files (mocks/sim/dataset.py).", """\
  blightscout sim dataset --out data/sim_symptoms
  blightscout sim dataset --train-trees 4 --val-trees 2 --views 10 --out tiny/
  blightscout sim dataset --min-distance 0.5 --crook-fraction 0.7 --out far/
""")
    s.add_argument("--out", required=True, metavar="DIR", help="output directory (required)")
    s.add_argument("--train-trees", type=int, default=40, help="random trees of the train split (default: 40)")
    s.add_argument("--val-trees", type=int, default=8, help="held-out trees of the val split (default: 8)")
    s.add_argument("--views", type=int, default=30, help="views per tree (default: 30)")
    s.add_argument("--seed", type=int, default=1000,
                   help="first tree seed, >= 100; train trees take the next seeds, then val (default: 1000)")
    s.add_argument("--size", default="448x336",
                   help="processing resolution WxH of images and labels (default: 448x336, [perception])")
    s.add_argument("--min-distance", type=float, default=0.15, metavar="M",
                   help="camera distance from the target point, lower bound in m (default: 0.15)")
    s.add_argument("--max-distance", type=float, default=0.9, metavar="M",
                   help="camera distance from the target point, upper bound in m (default: 0.9)")
    s.add_argument("--symptom-fraction", type=float, default=0.7,
                   help="share of the views aimed at a symptom, the rest at the ROI (default: 0.7)")
    s.add_argument("--crook-fraction", type=float, default=None,
                   help="share of the symptom views aimed at a shepherd's crook (default: uniform over the "
                        "tree's symptoms)")

    p = _verb(sub, "config", "the resolved configuration: show",
              "What a setup resolves to, key by key, and where each value came from.", """\
  blightscout config show
  blightscout config show --config field.toml --set run.speed_scale=0.3
""")
    csub = p.add_subparsers(dest="config_verb", metavar="STEP")
    c = _verb(csub, "show", "print every resolved value with its source (default, file, flag)",
              "Print the resolved configuration as TOML lines, each with its source: a --set flag, the "
              "config file, the embedded base it is read over (simulation or field defaults), or the "
              "options dataclass's default.", """\
  blightscout config show --config field.toml
""")
    _config_args(c)

    p = _verb(sub, "doctor", "check a setup before a run: arm, trigger board, cameras, calibration, disk",
              "Check every part a run needs and print one line per check: OK, or what is wrong.", """\
  # the simulated setup
  blightscout doctor
  # every line must say OK before a field run
  blightscout doctor --config field.toml
  # also check that the arm takes the run's mode (enables it, then puts it back as found)
  blightscout doctor --config field.toml --enable
""")
    p.add_argument("--enable", action="store_true",
                   help="enable the arm's motors and enter the run's mode to check the controller takes it, then "
                        "put back the mode, state and motors found (default: read-only, nothing is sent that "
                        "changes the arm)")
    _config_args(p)
    return ap


# verb -> (module in blightscout.commands, what is missing if the module cannot be imported)
COMMANDS = {
    "inspect": "inspect", "drivers": "drivers", "record": "record", "replay": "replay", "recover": "recover",
    "info": "info", "export": "export", "view": "view", "calib": "calib", "experiment": "experiment",
    "workspace": "workspace", "row": "row",
    "sim": "sim", "doctor": "doctor", "config": "config_show",
}


def main(argv: list[str] | None = None) -> int:
    """Run one verb and return its exit status (README "Exit status"). Output to a pipe whose reader has gone
    (``blightscout config show | head``) ends the command quietly with status 1, as Python's docs recommend
    (library/signal.html, "Note on SIGPIPE"): no error line, no "Exception ignored" at exit.

    Run as the program (argv None), the objects left when the verb has returned are frozen out of the cyclic
    garbage collector (`gc.freeze()`, the `_exit_without_final_gc` below): the interpreter's shutdown then
    skips a full collection of everything an inspection built, which took 3 s of the 10 s exit goal after
    Ctrl-C at load ~25 on the 2-core VM (py-spy: the main thread in gc_collect_main after the last line).
    Every output, the recording and the bus sessions are closed by then (the sessions by bus.session's
    shutdown hook, which still runs); nothing is skipped but the freeing of memory the OS takes back anyway."""
    try:
        try:
            return _main(argv)
        finally:
            sys.stdout.flush()  # a pipe closed after the last print fails here, not at interpreter exit
            if argv is None:
                _exit_without_final_gc()
    except BrokenPipeError:
        if not stdout_reader_gone():
            raise
        return _stdout_closed()


def _exit_without_final_gc() -> None:
    """Move every object now alive to the collector's permanent generation (main's docstring: why)."""
    import gc

    gc.freeze()


def stdout_reader_gone() -> bool:
    """True when standard output is a pipe or socket whose reader has closed it (poll says POLLERR/POLLHUP
    on the write end), so a BrokenPipeError came from our own output and not from, say, a socket to the arm."""
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):  # replaced by a non-file object (tests capture it)
        return False
    if not hasattr(select, "poll"):
        return False
    poller = select.poll()
    poller.register(fd, select.POLLOUT)
    return any(ev & (select.POLLERR | select.POLLHUP) for _, ev in poller.poll(0))


def _stdout_closed() -> int:
    """Point standard output at /dev/null, so the flush at interpreter exit writes nowhere instead of failing
    again, and return EXIT_FAILED: the output was not all delivered."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())
    os.close(devnull)
    return EXIT_FAILED


def _main(argv: list[str] | None) -> int:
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
    except KeyboardInterrupt as e:   # blightscout.stop.StopSignalled says which signal (SIGTERM: 143)
        line, status = error_line(e)
        print(f"blightscout {args.verb}: {line}", file=sys.stderr)
        return status
    except SystemExit:
        raise
    except Exception as e:  # noqa: BLE001 - the CLI boundary: one line for every error (blightscout/errors.py)
        if isinstance(e, BrokenPipeError) and stdout_reader_gone():
            raise  # our own output's reader left: main() ends quietly
        line, status = error_line(e, context_of(args))
        if args.verbose:
            traceback.print_exc()
        print(f"blightscout {args.verb}: {line}", file=sys.stderr)
        return status


if __name__ == "__main__":
    sys.exit(main())
