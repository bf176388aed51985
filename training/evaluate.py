"""Held-out metrics of a detector ONNX model on a `blightscout sim dataset` split, through the loop's own runner
(pipeline/perception/yolo_seg.py) at its score threshold (default 0.3, the paper's) and mask threshold
(default 0.5, the runner's; the simulated loop runs 0.15 / 0.3).

    python -m training.evaluate MODEL.onnx DATASET_DIR [--split val] [--threshold 0.3] [--mask-threshold 0.5]
                                [--out metrics.json]

Per class: pixel precision / recall / IoU of the union of the detections' masks against the renderer's
instance masks; instance recall (an instance with >= 20 visible pixels counts as found when >= 50 % of its
pixels are covered by detections of its class) per distance band of its median depth; false-positive
detections per image (a detection whose mask touches no instance of its class). Mean inference time per image.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import cv2
import numpy as np

from pipeline.perception.detection import integer_box
from pipeline.perception.yolo_seg import YoloSegDetector, YoloSegOptions

BANDS = ((0.0, 0.3), (0.3, 0.5), (0.5, 0.7), (0.7, 0.9), (0.9, 10.0))


def evaluate(model: str, root: Path, split: str, threshold: float, mask_threshold: float = 0.5) -> dict:
    det = YoloSegDetector(YoloSegOptions(model_path=model, score_threshold=threshold, mask_threshold=mask_threshold,
                                         full_resolution=False))
    meta = [json.loads(line) for line in (root / "meta" / f"{split}.jsonl").read_text().splitlines()]
    px = {c: {"tp": 0, "fp": 0, "fn": 0} for c in (0, 1)}
    found = {c: {b: [0, 0] for b in BANDS} for c in (0, 1)}
    fp_dets, n_dets, times = 0, 0, []
    for m in meta:
        img = cv2.imread(str(root / m["image"]))[:, :, ::-1].copy()
        ids = cv2.imread(str(root / "masks" / split / Path(m["image"]).name), cv2.IMREAD_UNCHANGED).astype(np.int64) - 1
        h, w = ids.shape
        t0 = time.perf_counter()
        dets = det.detect(img)
        times.append(time.perf_counter() - t0)
        pred = {c: np.zeros((h, w), bool) for c in (0, 1)}
        truth = {c: np.zeros((h, w), bool) for c in (0, 1)}
        for inst in m["instances"]:
            if inst["class_id"] in truth:
                truth[inst["class_id"]] |= ids == inst["id"]
        for d in dets:
            x1, y1, x2, y2 = integer_box(d.box_xyxy, w, h)
            full = np.zeros((h, w), bool)
            full[y1:y2, x1:x2] = d.mask
            pred[d.class_id] |= full
            n_dets += 1
            fp_dets += not (full & truth[d.class_id]).any()
        for c in (0, 1):
            px[c]["tp"] += int((pred[c] & truth[c]).sum())
            px[c]["fp"] += int((pred[c] & ~truth[c]).sum())
            px[c]["fn"] += int((~pred[c] & truth[c]).sum())
        for inst in m["instances"]:
            c, z = inst["class_id"], inst["median_depth_m"]
            if c not in pred or inst["visible_px"] < 20 or z is None:
                continue
            mask = ids == inst["id"]
            band = next(b for b in BANDS if b[0] <= z < b[1])
            found[c][band][1] += 1
            found[c][band][0] += int((pred[c] & mask).sum() >= 0.5 * mask.sum())
    names = {0: "shepherds_crook", 1: "canker"}
    out = {"model": model, "split": split, "images": len(meta), "score_threshold": threshold,
           "mask_threshold": mask_threshold,
           "detections_per_image": n_dets / max(len(meta), 1),
           "false_positive_detections_per_image": fp_dets / max(len(meta), 1),
           "inference_ms_mean": 1000 * float(np.mean(times)), "classes": {}}
    for c, name in names.items():
        p = px[c]
        prec = p["tp"] / max(p["tp"] + p["fp"], 1)
        rec = p["tp"] / max(p["tp"] + p["fn"], 1)
        iou = p["tp"] / max(p["tp"] + p["fp"] + p["fn"], 1)
        bands = {f"{lo:.1f}-{hi:.1f} m": {"found": f, "instances": n, "recall": round(f / n, 3) if n else None}
                 for (lo, hi), (f, n) in found[c].items()}
        tot_f = sum(f for f, _ in found[c].values())
        tot_n = sum(n for _, n in found[c].values())
        out["classes"][name] = {"pixel_precision": round(prec, 3), "pixel_recall": round(rec, 3),
                                "pixel_iou": round(iou, 3), "instance_recall": round(tot_f / max(tot_n, 1), 3),
                                "instances": tot_n, "by_distance": bands}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(prog="python -m training.evaluate")
    ap.add_argument("model")
    ap.add_argument("dataset")
    ap.add_argument("--split", default="val")
    ap.add_argument("--threshold", type=float, default=0.3)
    ap.add_argument("--mask-threshold", type=float, default=0.5,
                    help="mask threshold (default: 0.5, the runner's; simulated runs use 0.3)")
    ap.add_argument("--out")
    a = ap.parse_args()
    res = evaluate(a.model, Path(a.dataset), a.split, a.threshold, a.mask_threshold)
    text = json.dumps(res, indent=1)
    print(text)
    if a.out:
        Path(a.out).write_text(text + "\n")


if __name__ == "__main__":
    main()
