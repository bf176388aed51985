"""Perception per capture: ms for rectify, stereo, detection and lifting at several processing resolutions,
with SGBM and the SIMULATED oracle detector, on SIMULATED captures of benchmark tree 1 (raw distorted
1440 x 1080 pairs from mocks/sim, rectified with the rig's calibration). Also the depth quality per resolution
against the renderer's ground-truth depth, and the ONNX YOLO-seg detector's time on a RANDOM-WEIGHT graph
with YOLO26-seg's I/O (no real weights can be downloaded here; its outputs are meaningless, only its cost is
measured: ~4.1 GMAC at 640 x 640, YOLO26n-seg is ~4.55 GMAC).

    python -m benchmarks perception [--repeat 5] [--sizes 448x224,448x336,640x480,720x540]
"""
from __future__ import annotations

import argparse
import os
import tempfile
from pathlib import Path

import cv2
import numpy as np

from benchmarks.common import percentile_ms, print_table, time_calls
from calib.stereo_model import load_rig_stereo_model
from pipeline.perception import (OracleOptions, Perception, PerceptionConfig, StereoFrame, YoloSegDetector,
                                 YoloSegOptions)

STAGES = ("rectify", "stereo", "detection", "lifting", "total")


def simulated_captures(stereo_model, n_views: int):
    """SIMULATED frames of benchmark tree 1: the camera 0.5-0.8 m in front of its symptoms."""
    from mocks.sim.benchmark_trees import benchmark_tree
    from mocks.sim.renderer import StereoRenderer, look_at

    tree = benchmark_tree(1)
    frames, gt_depths = [], []
    with StereoRenderer(tree, stereo_model) as r:
        for k, s in enumerate(tree.instances[:n_views]):
            p = np.asarray(s.position)
            T = look_at(p + (0.5 + 0.3 * (k % 2)) * np.asarray(s.facing), p)
            f = r.render(T, noise_seed=k)
            frames.append(StereoFrame(k, k, f.left, f.right, T, f.instance_ids_left, f.instances, simulated=True))
            gt_depths.append(f.depth_left)
    return frames, gt_depths


def chain_timings(chain: Perception, frames, repeat: int) -> dict[str, list[float]]:
    """Seconds per stage (STAGES) of `repeat` passes of `chain` over `frames`, after one untimed capture."""
    chain.process(frames[0])
    totals: dict[str, list[float]] = {k: [] for k in STAGES}
    for _ in range(repeat):
        for f in frames:
            for k, v in chain.process(f).timings_s.items():
                totals[k].append(v)
    return totals


def depth_quality(perception: Perception, frames, gt_depths, size) -> tuple[float, float, float]:
    """(% of pixels with true depth in the matcher's working range that get a depth within 2 %,
    median |error| in mm of those measured, % of background pixels (nothing within 1.5 m) given a phantom
    depth inside the working range)."""
    good, total, errs, phantom, background = 0, 0, [], 0, 0
    o = perception.cfg.sgbm
    for f, gt in zip(frames, gt_depths):
        res = perception.process(f)
        z_true = perception.stereo_model.rectify_labels(gt.astype(np.float32), size)
        in_range = np.isfinite(z_true) & (z_true >= o.min_depth_m) & (z_true <= o.max_depth_m)
        z = res.depth_m
        ok = in_range & np.isfinite(z)
        rel = np.abs(z[ok] - z_true[ok]) / z_true[ok]
        good += int((rel < 0.02).sum())
        total += int(in_range.sum())
        errs.append(np.abs(z[ok] - z_true[ok]))
        far = ~np.isfinite(z_true) | (z_true > 1.5)
        background += int(far.sum())
        phantom += int((far & np.isfinite(z) & (z <= o.max_depth_m)).sum())
    return (100.0 * good / max(total, 1), float(np.median(np.concatenate(errs)) * 1e3),
            100.0 * phantom / max(background, 1))


def main(argv: list[str]) -> None:
    ap = argparse.ArgumentParser(prog="python -m benchmarks perception", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=5, help="timed passes over the captures")
    ap.add_argument("--views", type=int, default=4, help="simulated captures")
    ap.add_argument("--sizes", default="448x224,448x336,640x480,720x540", help="processing resolutions WxH")
    args = ap.parse_args(argv)
    sm = load_rig_stereo_model()
    frames, gt_depths = simulated_captures(sm, args.views)
    sizes = [tuple(int(v) for v in s.split("x")) for s in args.sizes.split(",")]
    default = PerceptionConfig()
    rows = []
    for w, h in sizes:
        cfg = PerceptionConfig(width=w, height=h, oracle=OracleOptions(seed=1))
        perception = Perception(cfg, sm)
        samples = {k: [] for k in STAGES}
        perception.process(frames[0])  # warm-up
        for _ in range(args.repeat):
            for f in frames:
                t = perception.process(f).timings_s
                for k in STAGES:
                    samples[k].append(t[k])
        pct, med_mm, phantom = depth_quality(perception, frames, gt_depths, (w, h))
        mark = " (default)" if (w, h) == default.size else ""
        rows.append([f"{w}x{h}{mark}", perception.matcher.num_disparities,
                     *[percentile_ms(samples[k], 50) for k in STAGES], percentile_ms(samples["total"], 90),
                     percentile_ms(samples["total"], 0), pct, med_mm, phantom])
    print(f"load average before timing: {os.getloadavg()[0]:.2f} (the 2 cores are shared; min is closest to idle)")
    print_table("perception per capture: SGBM + oracle (SIMULATED captures of sim tree 1, raw 1440x1080), ms p50",
                ["resolution", "ndisp", *[f"{k}_ms" for k in STAGES], "total_p90_ms", "total_min_ms",
                 "depth_ok_2pct_%", "median_err_mm", "phantom_bg_%"], rows,
                packages=["opencv-python-headless", "onnxruntime"])

    from tests.pipeline.perception.onnx_graphs import random_yolo26_graph

    with tempfile.TemporaryDirectory() as tmp:
        path, macs = random_yolo26_graph(Path(tmp) / "yolo26_random.onnx", (640, 640), width=32)
        det = YoloSegDetector(YoloSegOptions(model_path=str(path)))
        left_rect = sm.rectify(frames[0].left, "left")
        small = cv2.resize(left_rect, default.size, interpolation=cv2.INTER_AREA)
        rows = []
        for name, img in (("full-res rectified 1440x1080", left_rect),
                          (f"processing {default.width}x{default.height}", small)):
            s = time_calls(lambda: det.detect(img), args.repeat * 2, warmup=2)
            rows.append([f"detector alone, {name}", f"{macs / 1e9:.2f}", percentile_ms(s, 50),
                         percentile_ms(s, 90)])
        # the whole chain with the ONNX detector instead of the oracle (full-resolution left for the detector)
        chain = Perception(PerceptionConfig(detector="yolo", yolo=YoloSegOptions(model_path=str(path))), sm)
        totals = chain_timings(chain, frames, args.repeat)
        for k in STAGES:
            rows.append([f"chain {default.width}x{default.height} SGBM + ONNX YOLO: {k}", f"{macs / 1e9:.2f}",
                         percentile_ms(totals[k], 50), percentile_ms(totals[k], 90)])
    print_table("ONNX YOLO-seg detector (RANDOM-WEIGHT graph with YOLO26-seg I/O, 640x640, 2 ORT threads): "
                "letterbox + inference + decode", ["what", "GMAC", "p50_ms", "p90_ms"], rows,
                packages=["onnxruntime"])

if __name__ == "__main__":
    import sys

    main(sys.argv[1:])
