"""A small symptom segmentation network, trained on `blightscout sim dataset` output, exported to ONNX in the
YOLOv8-seg layout that pipeline/perception/yolo_seg.py runs (optional `[train]` extra: torch).

The network is a fully-convolutional semantic segmenter: two sigmoid channels (shepherds_crook, canker) at
stride 4. The export wraps it into the YOLOv8/11-seg I/O contract:
    output1 [1, 2, H/4, W/4]  prototypes = the two class logit maps
    output0 [1, 4 + 2 + 2, N] one column per stride-8 cell (N = H/8 * W/8): a fixed box of `box_px` centred
                              on the cell (cx, cy, w, h), the two class scores = the 2x2 max of the class
                              probabilities over the cell, and mask coefficients = one-hot of the cell's
                              best class (so a detection's mask is its class's probability map > 0.5,
                              cropped to its box)
so the runner's per-class NMS keeps local maxima of the probability maps and each detection carries the
pixels of its class around it. Metadata: task, names, stride, imgsz, end2end = False.

    python -m training.symptom_fcn train DATASET_DIR --out model.pt [--minutes 20] [--resume]
    python -m training.symptom_fcn export model.pt --out symptoms.onnx [--calibrate DATASET_DIR]

Training is CPU-friendly (torch.set_num_threads(2)), checkpointed every epoch and on time-out, resumable.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import cv2
import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

NAMES = {0: "shepherds_crook", 1: "canker"}
# symptom pixels are ~1 % of the cells: the loss weights them POS_WEIGHT times, which shifts the learnt logits by
# about log(POS_WEIGHT); the export subtracts that again so the scores are calibrated probabilities (the
# runner's 0.3 score and 0.5 mask thresholds then mean what they say)
POS_WEIGHT = 20.0
INPUT_W, INPUT_H = 448, 352          # letterboxed 448 x 336 processing images (8 px of padding top and bottom)


def conv(cin: int, cout: int, stride: int = 1, dilation: int = 1) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, 3, stride, padding=dilation, dilation=dilation, bias=False),
                         nn.BatchNorm2d(cout), nn.ReLU(inplace=True))


class SymptomFCN(nn.Module):
    """Image [B, 3, H, W] in [0, 1] -> class logits [B, 2, H/4, W/4]."""

    def __init__(self, width: int = 16):
        super().__init__()
        w = width
        self.s2 = conv(3, w, 2)
        self.s4 = nn.Sequential(conv(w, 2 * w, 2), conv(2 * w, 2 * w))
        self.s8 = nn.Sequential(conv(2 * w, 4 * w, 2), conv(4 * w, 4 * w), conv(4 * w, 4 * w, dilation=2),
                                conv(4 * w, 4 * w, dilation=4))
        self.fuse = conv(6 * w, 2 * w)
        self.head = nn.Conv2d(2 * w, 2, 1)
        nn.init.constant_(self.head.bias, -4.0)       # symptoms are rare: start near "background"

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        f4 = self.s4(self.s2(x))
        f8 = self.s8(f4)
        up = F.interpolate(f8, size=f4.shape[-2:], mode="bilinear", align_corners=False)
        return self.head(self.fuse(torch.cat([f4, up], 1)))


class YoloV8SegExport(nn.Module):
    """SymptomFCN wrapped in the YOLOv8-seg output contract (module docstring)."""

    def __init__(self, fcn: SymptomFCN, box_px: float = 48.0, logit_offset: float = float(np.log(POS_WEIGHT))):
        super().__init__()
        self.fcn = fcn
        self.box_px = box_px
        self.logit_offset = logit_offset
        gy, gx = torch.meshgrid(torch.arange(INPUT_H // 8), torch.arange(INPUT_W // 8), indexing="ij")
        self.register_buffer("cx", ((gx.reshape(-1).float() + 0.5) * 8)[None, None])
        self.register_buffer("cy", ((gy.reshape(-1).float() + 0.5) * 8)[None, None])

    def forward(self, images: torch.Tensor):
        logits = self.fcn(images) - self.logit_offset               # [1, 2, H/4, W/4], calibrated
        scores = F.max_pool2d(torch.sigmoid(logits), 2).flatten(2)  # [1, 2, N]
        best = (scores >= scores.max(dim=1, keepdim=True).values).float()
        wh = torch.full_like(self.cx, self.box_px)
        out0 = torch.cat([self.cx, self.cy, wh, wh, scores, best], 1)
        return out0, logits


def letterbox_np(img: np.ndarray) -> np.ndarray:
    h, w = img.shape[:2]
    top = (INPUT_H - h) // 2
    out = np.full((INPUT_H, INPUT_W) + img.shape[2:], 114 if img.ndim == 3 else -1, img.dtype)
    out[top:top + h, :w] = img
    return out


def load_split(root: Path, split: str) -> tuple[np.ndarray, np.ndarray]:
    """Images uint8 [N, 3, H, W] (letterboxed) and targets uint8 [N, 2, H/4, W/4] (a class is present in a
    stride-4 cell when any of its pixels is: max pooling keeps thin crooks)."""
    classes_of = {}
    for line in (root / "meta" / f"{split}.jsonl").read_text().splitlines():
        m = json.loads(line)
        classes_of[Path(m["image"]).stem] = {i["id"]: i["class_id"] for i in m["instances"]}
    xs, ys = [], []
    for p in sorted((root / "images" / split).glob("*.png")):
        img = cv2.imread(str(p))[:, :, ::-1]
        ids = cv2.imread(str(root / "masks" / split / p.name), cv2.IMREAD_UNCHANGED).astype(np.int64) - 1
        ids = letterbox_np(ids.astype(np.int32))
        tgt = np.zeros((2, INPUT_H, INPUT_W), np.uint8)
        for iid, cid in classes_of[p.stem].items():
            tgt[cid][ids == iid] = 1
        tgt = tgt.reshape(2, INPUT_H // 4, 4, INPUT_W // 4, 4).max(axis=(2, 4))
        xs.append(letterbox_np(np.ascontiguousarray(img)).transpose(2, 0, 1))
        ys.append(tgt)
    return np.stack(xs), np.stack(ys)


def train(args: argparse.Namespace) -> None:
    torch.set_num_threads(2)
    torch.manual_seed(0)
    root = Path(args.dataset)
    x, y = load_split(root, "train")
    print(f"train: {len(x)} images, positive cells crook {y[:, 0].mean():.4f} canker {y[:, 1].mean():.4f}", flush=True)
    model = SymptomFCN(args.width)
    opt = torch.optim.AdamW(model.parameters(), lr=args.lr, weight_decay=1e-4)
    state = {"epoch": 0, "seconds": 0.0, "log": []}
    ckpt = Path(args.out)
    if args.resume and ckpt.exists():
        saved = torch.load(ckpt, weights_only=False)
        model.load_state_dict(saved["model"])
        opt.load_state_dict(saved["opt"])
        state = saved["state"]
        print(f"resumed at epoch {state['epoch']} ({state['seconds'] / 60:.1f} min trained)", flush=True)
    pos_weight = torch.full((1, 2, 1, 1), POS_WEIGHT)
    rng = np.random.default_rng(state["epoch"])
    t_start = time.monotonic() - state["seconds"]

    def save() -> None:
        state["seconds"] = time.monotonic() - t_start
        torch.save({"model": model.state_dict(), "opt": opt.state_dict(), "state": state, "width": args.width,
                    "dataset": str(root)}, ckpt)

    out_of_time = False
    while not out_of_time:
        model.train()
        order = rng.permutation(len(x))
        losses = []
        for b in range(0, len(order), args.batch):
            idx = order[b:b + args.batch]
            xb = torch.from_numpy(x[idx]).float() / 255.0
            yb = torch.from_numpy(y[idx]).float()
            if rng.uniform() < 0.5:                                   # horizontal flip
                xb, yb = xb.flip(-1), yb.flip(-1)
            xb = xb * float(rng.uniform(0.7, 1.3))                     # flash brightness
            loss = F.binary_cross_entropy_with_logits(model(xb.clamp(0, 1)), yb, pos_weight=pos_weight)
            opt.zero_grad()
            loss.backward()
            opt.step()
            losses.append(float(loss.detach()))
            if time.monotonic() - t_start > args.minutes * 60:
                out_of_time = True
                break
        state["epoch"] += 1
        state["log"].append({"epoch": state["epoch"], "loss": float(np.mean(losses)),
                             "minutes": (time.monotonic() - t_start) / 60})
        print(f"epoch {state['epoch']}: loss {np.mean(losses):.4f}, {(time.monotonic() - t_start) / 60:.1f} min",
              flush=True)
        save()


def calibrate_offset(fcn: SymptomFCN, root: Path, offsets=(3.0, 3.5, 4.0, 4.5, 5.0, 5.5, 6.0, 7.0)) -> tuple[float, dict]:
    """The logit offset (subtracted at export) that maximises the mean over both classes of the pixel F1 of
    sigmoid(logit - offset) > 0.5 on the TRAIN split (the held-out split stays unseen), with the F1 per offset."""
    torch.set_num_threads(2)
    x, y = load_split(root, "train")
    counts = {o: np.zeros((2, 3)) for o in offsets}           # tp, fp, fn per class
    with torch.no_grad():
        for b in range(0, len(x), 8):
            logits = fcn(torch.from_numpy(x[b:b + 8]).float() / 255.0).numpy()
            t = y[b:b + 8].astype(bool)
            for o in offsets:
                p = logits > o
                counts[o] += np.stack([(p & t).sum(axis=(0, 2, 3)), (p & ~t).sum(axis=(0, 2, 3)),
                                       (~p & t).sum(axis=(0, 2, 3))], 1)
    f1 = {o: float(np.mean(2 * c[:, 0] / np.maximum(2 * c[:, 0] + c[:, 1] + c[:, 2], 1))) for o, c in counts.items()}
    return max(f1, key=f1.get), f1


def export(args: argparse.Namespace) -> None:
    saved = torch.load(args.checkpoint, weights_only=False)
    fcn = SymptomFCN(saved["width"])
    fcn.load_state_dict(saved["model"])
    fcn.eval()
    offset = float(np.log(POS_WEIGHT))
    if args.calibrate:
        offset, f1 = calibrate_offset(fcn, Path(args.calibrate))
        print("train-split pixel F1 by logit offset: " + ", ".join(f"{o:g}: {v:.3f}" for o, v in f1.items())
              + f" -> {offset:g}")
    wrapped = YoloV8SegExport(fcn, logit_offset=offset).eval()
    dummy = torch.zeros(1, 3, INPUT_H, INPUT_W)
    torch.onnx.export(wrapped, (dummy,), args.out, input_names=["images"], output_names=["output0", "output1"],
                      opset_version=17, dynamo=False)
    import onnx

    model = onnx.load(args.out)
    meta = {"task": "segment", "names": str(NAMES), "stride": "8", "imgsz": str([INPUT_H, INPUT_W]),
            "end2end": "False", "logit_offset": f"{offset:g}",
            "description": "blightscout SymptomFCN (SIMULATED training data), YOLOv8-seg layout"}
    for k, v in meta.items():
        e = model.metadata_props.add()
        e.key, e.value = k, v
    onnx.save(model, args.out)
    print(f"wrote {args.out} ({Path(args.out).stat().st_size / 1e6:.2f} MB)")


def main() -> None:
    ap = argparse.ArgumentParser(prog="python -m training.symptom_fcn")
    sub = ap.add_subparsers(dest="verb", required=True)
    t = sub.add_parser("train")
    t.add_argument("dataset")
    t.add_argument("--out", default="symptom_fcn.pt")
    t.add_argument("--minutes", type=float, default=20.0)
    t.add_argument("--batch", type=int, default=4)
    t.add_argument("--lr", type=float, default=3e-3)
    t.add_argument("--width", type=int, default=16)
    t.add_argument("--resume", action="store_true")
    e = sub.add_parser("export")
    e.add_argument("checkpoint")
    e.add_argument("--out", default="symptoms.onnx")
    e.add_argument("--calibrate", metavar="DATASET",
                   help="choose the logit offset on this dataset's train split (default: log(POS_WEIGHT))")
    args = ap.parse_args()
    train(args) if args.verb == "train" else export(args)


if __name__ == "__main__":
    main()
