"""The shipped detector network (models/symptom_fcn_sim.onnx) per capture on this machine: the detector alone
(letterbox + ONNX Runtime + decode) at the processing and the full resolution, and the whole perception chain
SGBM + the network on SIMULATED captures of tree 1 (goal: well under 250 ms per capture on 2 cores), also with
the 2 x 2 tiled inference the simulated runs use (perception.yolo.tiles = 2: five inferences per capture).

    python -m benchmarks detector [--repeat 5] [--views 4]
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
    args = ap.parse_args(argv)
    sm = load_rig_stereo_model()
    frames, _ = simulated_captures(sm, args.views)
    default = PerceptionConfig()
    det = YoloSegDetector(YoloSegOptions(model_path=str(MODEL)))
    left_rect = sm.rectify(frames[0].left, "left")
    small = cv2.resize(left_rect, default.size, interpolation=cv2.INTER_AREA)
    rows = []
    for name, img in ((f"processing {default.width}x{default.height}", small),
                      (f"full-res rectified {left_rect.shape[1]}x{left_rect.shape[0]}", left_rect)):
        s = time_calls(lambda: det.detect(img), args.repeat * 2, warmup=2)
        rows.append([f"detector alone, {name}", percentile_ms(s, 50), percentile_ms(s, 90)])
    for full, tiles in ((False, 1), (True, 1), (True, 2)):
        cfg = PerceptionConfig(detector="model", yolo=YoloSegOptions(model_path=str(MODEL), full_resolution=full,
                                                                     tiles=tiles))
        totals = chain_timings(Perception(cfg, sm), frames, args.repeat)
        where = ("full-res left" if full else "processing-res left") + (f", {tiles}x{tiles} tiles + whole" if tiles > 1 else "")
        for k in ("detection", "total"):
            rows.append([f"chain SGBM + network ({where}): {k}", percentile_ms(totals[k], 50),
                         percentile_ms(totals[k], 90)])
    print(f"load average before timing: {os.getloadavg()[0]:.2f} (the 2 cores are shared)")
    print_table(f"detector network {MODEL.name} (448x352 input, 2 ORT threads), ms", ["what", "p50_ms", "p90_ms"],
                rows, packages=["onnxruntime"])


if __name__ == "__main__":
    import sys

    main(sys.argv[1:])
