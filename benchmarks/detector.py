"""The shipped detector network (models/symptom_fcn_sim.onnx) per capture on this machine: the detector alone
(letterbox + ONNX Runtime + decode) at the processing and the full resolution, and the whole perception chain
SGBM + the network on SIMULATED captures of tree 1 (goal: well under 250 ms per capture on 2 cores), also with
the 2 x 2 tiled inference the simulated runs use (perception.yolo.tiles = 2: five inferences per capture).

    python -m benchmarks detector [--repeat 5] [--views 4]
    python -m benchmarks detector --model NEW.onnx --against models/symptom_fcn_sim.onnx [--repeat 10]

With --against, two networks side by side in one process on the same captures, their passes interleaved
(A, B, A, B, ...) so the shared machine's load hits both alike: the detector alone and the perception chain
(full-resolution left, as the loop runs it) per model, and the ratio of the p50s.
"""
from __future__ import annotations

import argparse
import os

import cv2

from benchmarks.common import percentile_ms, print_table, time_calls
from benchmarks.perception import chain_timings, simulated_captures
from calib.stereo_model import load_rig_stereo_model
from models import SIM_SYMPTOM_DETECTOR
from pipeline.perception import Perception, PerceptionConfig, YoloSegDetector, YoloSegOptions

MODEL = SIM_SYMPTOM_DETECTOR


def main(argv: list[str]) -> None:
    ap = argparse.ArgumentParser(prog="python -m benchmarks detector", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=5, help="timed passes over the captures")
    ap.add_argument("--views", type=int, default=4, help="simulated captures")
    ap.add_argument("--model", default=str(MODEL), help=f"the network to time (default: {MODEL})")
    ap.add_argument("--against", default=None, metavar="ONNX",
                    help="a second network timed beside --model, interleaved; prints the p50 ratio")
    args = ap.parse_args(argv)
    if args.against:
        return compare(args.model, args.against, args.repeat, args.views)
    sm = load_rig_stereo_model()
    frames, _ = simulated_captures(sm, args.views)
    default = PerceptionConfig()
    det = YoloSegDetector(YoloSegOptions(model_path=args.model))
    left_rect = sm.rectify(frames[0].left, "left")
    small = cv2.resize(left_rect, default.size, interpolation=cv2.INTER_AREA)
    rows = []
    for name, img in ((f"processing {default.width}x{default.height}", small),
                      (f"full-res rectified {left_rect.shape[1]}x{left_rect.shape[0]}", left_rect)):
        s = time_calls(lambda: det.detect(img), args.repeat * 2, warmup=2)
        rows.append([f"detector alone, {name}", percentile_ms(s, 50), percentile_ms(s, 90)])
    for full, tiles in ((False, 1), (True, 1), (True, 2)):
        cfg = PerceptionConfig(detector="model", yolo=YoloSegOptions(model_path=args.model, full_resolution=full,
                                                                     tiles=tiles))
        totals = chain_timings(Perception(cfg, sm), frames, args.repeat)
        where = ("full-res left" if full else "processing-res left") + (f", {tiles}x{tiles} tiles + whole" if tiles > 1 else "")
        for k in ("detection", "total"):
            rows.append([f"chain SGBM + network ({where}): {k}", percentile_ms(totals[k], 50),
                         percentile_ms(totals[k], 90)])
    print(f"load average before timing: {os.getloadavg()[0]:.2f} (the 2 cores are shared)")
    print_table(f"detector network {os.path.basename(args.model)} (2 ORT threads), ms", ["what", "p50_ms", "p90_ms"],
                rows, packages=["onnxruntime"])


def compare(model: str, against: str, repeat: int, views: int) -> None:
    """`model` and `against` side by side (module docstring)."""
    sm = load_rig_stereo_model()
    frames, _ = simulated_captures(sm, views)
    left_rect = sm.rectify(frames[0].left, "left")
    paths = {"model": model, "against": against}
    dets = {k: YoloSegDetector(YoloSegOptions(model_path=p)) for k, p in paths.items()}
    chains = {k: Perception(PerceptionConfig(detector="model", yolo=YoloSegOptions(model_path=p)), sm)
              for k, p in paths.items()}
    alone: dict[str, list] = {k: [] for k in paths}
    chain: dict[str, list] = {k: [] for k in paths}
    load0 = os.getloadavg()[0]
    for _ in range(repeat):
        for k in paths:
            alone[k].extend(time_calls(lambda: dets[k].detect(left_rect), 2, warmup=1))
            chain[k].extend(chain_timings(chains[k], frames, 1)["total"])
    rows = []
    for what, d in (("detector alone, full-res rectified left", alone), ("chain SGBM + network, full-res left", chain)):
        a, b = percentile_ms(d["model"], 50), percentile_ms(d["against"], 50)
        rows.append([what, a, b, a / b])
    print(f"load average before / after timing: {load0:.2f} / {os.getloadavg()[0]:.2f} (the 2 cores are shared)")
    print_table(f"{os.path.basename(model)} vs {os.path.basename(against)}, p50 ms, interleaved, {repeat} rounds",
                ["what", "model_p50_ms", "against_p50_ms", "ratio"], rows, packages=["onnxruntime"])
    return None


if __name__ == "__main__":
    import sys

    main(sys.argv[1:])
