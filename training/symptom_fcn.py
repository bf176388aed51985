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

    python -m training.symptom_fcn train DATASET_DIR [DATASET_DIR ...] --out model.pt [--minutes 20] [--resume]
        [--epochs N] [--init SHIPPED.onnx] [--crop WxH] [--crook-pos-weight W] [--dice W] [--seed S]
    python -m training.symptom_fcn export model.pt --out symptoms.onnx [--calibrate DATASET_DIR] [--per-class-offset]

Training is CPU-friendly (torch.set_num_threads(2)), checkpointed every epoch, resumable. Time-boxed (--minutes
only, the original recipe) or a fixed number of epochs (--epochs: cosine learning rate, each epoch's draws seeded
by (seed, epoch), only whole epochs are saved, so a resumed run ends with the same weights as an uninterrupted
one). --init fine-tunes an exported model (its BatchNorm statistics are rebuilt and kept, init_from_onnx);
--crop trains on crops, centred on a crook / canker cell with probability --crop-crook / --crop-canker; the crook
channel can get its own BCE weight and a soft-Dice term. --per-class-offset calibrates one logit offset per class.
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

    def __init__(self, fcn: SymptomFCN, box_px: float = 48.0,
                 logit_offset: float | torch.Tensor = float(np.log(POS_WEIGHT))):
        """logit_offset: one value, or a [1, 2, 1, 1] tensor (one per class)."""
        super().__init__()
        self.fcn = fcn
        self.box_px = box_px
        if isinstance(logit_offset, torch.Tensor):
            self.register_buffer("logit_offset", logit_offset.float())
        else:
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


def init_from_onnx(model: SymptomFCN, onnx_path: str, images: np.ndarray) -> None:
    """Load the weights of an exported SymptomFCN ONNX file (this module's export; the exporter folded each
    BatchNorm into its convolution) into `model`, same width. Each BatchNorm is rebuilt so that the network
    computes exactly the exported function in eval mode and about the same in train mode: running mean/var =
    the per-channel mean/var of its convolution's output over `images` (uint8 [N, 3, H, W]), weight =
    sqrt(var + eps), bias = mean + the folded bias."""
    import onnx
    from onnx import numpy_helper

    g = onnx.load(onnx_path).graph
    inits = {i.name: numpy_helper.to_array(i) for i in g.initializer}
    convs = [n for n in g.node if n.op_type == "Conv"]
    blocks = [m for m in model.modules() if isinstance(m, nn.Sequential) and len(m) == 3
              and isinstance(m[0], nn.Conv2d) and isinstance(m[1], nn.BatchNorm2d)]
    if len(convs) != len(blocks) + 1:
        raise ValueError(f"{onnx_path}: {len(convs)} convolutions, the SymptomFCN has {len(blocks) + 1}")
    biases = []
    with torch.no_grad():
        for node, blk in zip(convs[:-1], blocks):
            w, b = inits[node.input[1]].copy(), inits[node.input[2]].copy()
            if tuple(w.shape) != tuple(blk[0].weight.shape):
                raise ValueError(f"{onnx_path}: conv {tuple(w.shape)} vs the model's {tuple(blk[0].weight.shape)}"
                                 " (another width?)")
            blk[0].weight.copy_(torch.from_numpy(w))
            bn = blk[1]
            bn.running_mean.zero_()
            bn.running_var.fill_(1.0 - bn.eps)
            bn.weight.fill_(1.0)
            bn.bias.copy_(torch.from_numpy(b))
            biases.append(torch.from_numpy(b))
        model.head.weight.copy_(torch.from_numpy(inits[convs[-1].input[1]].copy()))
        model.head.bias.copy_(torch.from_numpy(inits[convs[-1].input[2]].copy()))
        stats: dict[int, list[torch.Tensor]] = {}
        hooks = [blk[0].register_forward_hook(
            lambda mod, inp, out, k=k: stats.setdefault(k, []).append(out.transpose(0, 1).flatten(1)))
            for k, blk in enumerate(blocks)]
        model.eval()
        for b0 in range(0, len(images), 4):
            model(torch.from_numpy(images[b0:b0 + 4]).float() / 255.0)
        for h in hooks:
            h.remove()
        for k, blk in enumerate(blocks):
            y = torch.cat(stats[k], 1)
            mu, var = y.mean(1), y.var(1, unbiased=False)
            bn = blk[1]
            bn.running_mean.copy_(mu)
            bn.running_var.copy_(var)
            bn.weight.copy_(torch.sqrt(var + bn.eps))
            bn.bias.copy_(mu + biases[k])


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


def load_splits(roots: list[Path], split: str) -> tuple[np.ndarray, np.ndarray]:
    """`load_split` of each dataset root, concatenated in the order given."""
    parts = [load_split(r, split) for r in roots]
    return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])


def crop_origin(tgt: np.ndarray, crop_hw: tuple[int, int], rng: np.random.Generator,
                class_fractions: tuple[float, float]) -> tuple[int, int]:
    """Top-left (y, x) in input pixels, multiples of 8, of a crop_hw crop of a letterboxed image whose
    stride-4 targets are `tgt` [2, H/4, W/4]: with probability class_fractions[c] centred (+- a quarter crop)
    on a random positive cell of class c when the image has one, else uniform."""
    ch, cw = crop_hw
    u, pick = rng.uniform(), None
    if u < class_fractions[0] + class_fractions[1]:
        c = 0 if u < class_fractions[0] else 1
        ys, xs = np.nonzero(tgt[c])
        if len(ys):
            k = int(rng.integers(len(ys)))
            pick = (4 * ys[k] + 2 - ch // 2 + int(rng.integers(-ch // 4, ch // 4 + 1)),
                    4 * xs[k] + 2 - cw // 2 + int(rng.integers(-cw // 4, cw // 4 + 1)))
    if pick is None:
        pick = (int(rng.integers(0, INPUT_H - ch + 1)), int(rng.integers(0, INPUT_W - cw + 1)))
    y0 = int(np.clip(pick[0], 0, INPUT_H - ch)) // 8 * 8
    x0 = int(np.clip(pick[1], 0, INPUT_W - cw)) // 8 * 8
    return y0, x0


def soft_dice(logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """1 - soft Dice of sigmoid(logits) against the binary target, over the whole batch (one channel)."""
    p = torch.sigmoid(logits)
    return 1.0 - (2.0 * (p * target).sum() + 1.0) / (p.sum() + target.sum() + 1.0)


def train(args: argparse.Namespace) -> None:
    """Train SymptomFCN on the train splits of args.dataset (one or more dataset dirs), checkpointing to
    args.out every epoch. With args.epochs the run is a fixed number of epochs (cosine learning rate, each
    epoch's draws seeded by (seed, epoch): a resumed run repeats an uninterrupted one); args.minutes caps the
    wall time either way (a time-boxed run's last epoch is cut short)."""
    torch.set_num_threads(2)
    seed = getattr(args, "seed", 0)
    torch.manual_seed(seed)
    roots = [Path(d) for d in (args.dataset if isinstance(args.dataset, (list, tuple)) else [args.dataset])]
    x, y = load_splits(roots, "train")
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
    elif getattr(args, "init", None):
        init_from_onnx(model, args.init, x[np.random.default_rng(seed).permutation(len(x))[:16]])
        print(f"initialised from {args.init}", flush=True)
    epochs = getattr(args, "epochs", None)
    crop = getattr(args, "crop", None)
    crop_hw = None if not crop else tuple(int(v) for v in reversed(crop.lower().split("x")))
    if crop_hw and (crop_hw[0] % 8 or crop_hw[1] % 8 or crop_hw[0] > INPUT_H or crop_hw[1] > INPUT_W):
        raise ValueError(f"--crop: WxH multiples of 8 within {INPUT_W}x{INPUT_H}, got {crop}")
    crop_classes = (getattr(args, "crop_crook", 0.5), getattr(args, "crop_canker", 0.2))
    crook_pw = getattr(args, "crook_pos_weight", POS_WEIGHT)
    dice_w = getattr(args, "dice", 0.0)
    pos_weight = torch.tensor([crook_pw, POS_WEIGHT]).reshape(1, 2, 1, 1)
    t_start = time.monotonic() - state["seconds"]
    config = {k: getattr(args, k, None) for k in ("width", "lr", "batch", "epochs", "init", "crop", "crop_crook",
                                                  "crop_canker", "crook_pos_weight", "dice", "seed")}

    def save() -> None:
        state["seconds"] = time.monotonic() - t_start
        torch.save({"model": model.state_dict(), "opt": opt.state_dict(), "state": state, "width": args.width,
                    "dataset": [str(r) for r in roots], "config": config}, ckpt)

    out_of_time = False
    frozen_bn = bool(getattr(args, "init", None))
    while not out_of_time and (epochs is None or state["epoch"] < epochs):
        model.train()
        if frozen_bn:          # fine-tuning with small batches: keep the initial model's BatchNorm statistics
            for m in model.modules():
                if isinstance(m, nn.BatchNorm2d):
                    m.eval()
        rng = np.random.default_rng([seed, state["epoch"]])
        if epochs is not None:
            for g in opt.param_groups:
                g["lr"] = args.lr * 0.5 * (1.0 + np.cos(np.pi * state["epoch"] / epochs))
        order = rng.permutation(len(x))
        losses = []
        for b in range(0, len(order), args.batch):
            idx = order[b:b + args.batch]
            if crop_hw:
                ch, cw = crop_hw
                xs_, ys_ = [], []
                for i in idx:
                    y0, x0 = crop_origin(y[i], crop_hw, rng, crop_classes)
                    xs_.append(x[i, :, y0:y0 + ch, x0:x0 + cw])
                    ys_.append(y[i, :, y0 // 4:(y0 + ch) // 4, x0 // 4:(x0 + cw) // 4])
                xb = torch.from_numpy(np.stack(xs_)).float() / 255.0
                yb = torch.from_numpy(np.stack(ys_)).float()
            else:
                xb = torch.from_numpy(x[idx]).float() / 255.0
                yb = torch.from_numpy(y[idx]).float()
            if rng.uniform() < 0.5:                                   # horizontal flip
                xb, yb = xb.flip(-1), yb.flip(-1)
            xb = xb * float(rng.uniform(0.7, 1.3))                     # flash brightness
            logits = model(xb.clamp(0, 1))
            loss = F.binary_cross_entropy_with_logits(logits, yb, pos_weight=pos_weight)
            if dice_w:
                loss = loss + dice_w * soft_dice(logits[:, 0] - float(np.log(crook_pw)), yb[:, 0])
            opt.zero_grad()
            loss.backward()
            opt.step()
            losses.append(float(loss.detach()))
            if time.monotonic() - t_start > args.minutes * 60:
                out_of_time = True
                break
        if out_of_time and epochs is not None:
            # a fixed-epoch run keeps only whole epochs: --resume repeats this one from its start, so the
            # result is the same as one uninterrupted run
            print(f"out of time in epoch {state['epoch'] + 1}: not saved, resume repeats it", flush=True)
            break
        state["epoch"] += 1
        state["log"].append({"epoch": state["epoch"], "loss": float(np.mean(losses)),
                             "minutes": (time.monotonic() - t_start) / 60})
        print(f"epoch {state['epoch']}: loss {np.mean(losses):.4f}, {(time.monotonic() - t_start) / 60:.1f} min",
              flush=True)
        save()


def calibrate_offset(fcn: SymptomFCN, root: Path, offsets=(2.0, 2.5, 3.0, 3.5, 4.0, 4.5, 5.0, 5.5, 6.0, 7.0),
                     per_class: bool = False) -> tuple[float | tuple[float, float], dict]:
    """The logit offset (subtracted at export) that maximises the pixel F1 of sigmoid(logit - offset) > 0.5
    on the TRAIN split of `root` (the held-out split stays unseen): the mean over both classes of the F1
    (one offset), or with `per_class` each class's own (crook, canker). Also the F1 per offset (mean over
    classes, or per class)."""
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
    f1c = {o: 2 * c[:, 0] / np.maximum(2 * c[:, 0] + c[:, 1] + c[:, 2], 1) for o, c in counts.items()}
    if per_class:
        best = tuple(float(max(offsets, key=lambda o: f1c[o][k])) for k in (0, 1))
        return best, {o: (float(v[0]), float(v[1])) for o, v in f1c.items()}
    f1 = {o: float(np.mean(v)) for o, v in f1c.items()}
    return max(f1, key=f1.get), f1


def export(args: argparse.Namespace) -> None:
    saved = torch.load(args.checkpoint, weights_only=False)
    fcn = SymptomFCN(saved["width"])
    fcn.load_state_dict(saved["model"])
    fcn.eval()
    offset: float | tuple[float, float] = float(np.log(POS_WEIGHT))
    per_class = getattr(args, "per_class_offset", False)
    if args.calibrate:
        offset, f1 = calibrate_offset(fcn, Path(args.calibrate), per_class=per_class)
        print("train-split pixel F1 by logit offset: " + ", ".join(
            f"{o:g}: " + (f"{v[0]:.3f}/{v[1]:.3f}" if per_class else f"{v:.3f}") for o, v in f1.items())
            + f" -> {offset}")
    off_t = torch.tensor(offset, dtype=torch.float32).reshape(1, -1, 1, 1) if per_class else float(offset)
    wrapped = YoloV8SegExport(fcn, logit_offset=off_t).eval()
    dummy = torch.zeros(1, 3, INPUT_H, INPUT_W)
    torch.onnx.export(wrapped, (dummy,), args.out, input_names=["images"], output_names=["output0", "output1"],
                      opset_version=17, dynamo=False)
    import onnx

    model = onnx.load(args.out)
    off_s = json.dumps([round(float(o), 4) for o in offset]) if per_class else f"{offset:g}"
    meta = {"task": "segment", "names": str(NAMES), "stride": "8", "imgsz": str([INPUT_H, INPUT_W]),
            "end2end": "False", "logit_offset": off_s,
            "description": "blightscout SymptomFCN (SIMULATED training data), YOLOv8-seg layout"}
    for key, arg in (("class_score_thresholds", "score_thresholds"), ("class_mask_thresholds", "mask_thresholds")):
        if getattr(args, arg, None):
            meta[key] = json.dumps([float(v) for v in getattr(args, arg).split(",")])
    for k, v in meta.items():
        e = model.metadata_props.add()
        e.key, e.value = k, v
    onnx.save(model, args.out)
    print(f"wrote {args.out} ({Path(args.out).stat().st_size / 1e6:.2f} MB)")


def main() -> None:
    ap = argparse.ArgumentParser(prog="python -m training.symptom_fcn")
    sub = ap.add_subparsers(dest="verb", required=True)
    t = sub.add_parser("train")
    t.add_argument("dataset", nargs="+", help="dataset dirs (blightscout sim dataset); their train splits")
    t.add_argument("--out", default="symptom_fcn.pt")
    t.add_argument("--minutes", type=float, default=20.0)
    t.add_argument("--batch", type=int, default=4)
    t.add_argument("--lr", type=float, default=3e-3)
    t.add_argument("--width", type=int, default=16)
    t.add_argument("--resume", action="store_true")
    t.add_argument("--epochs", type=int, default=None,
                   help="fixed number of epochs, cosine learning rate (default: time-boxed by --minutes)")
    t.add_argument("--init", metavar="ONNX", default=None,
                   help="start from the weights of an exported SymptomFCN (same --width), e.g. the shipped model")
    t.add_argument("--seed", type=int, default=0, help="torch and data-order seed (default: 0)")
    t.add_argument("--crop", default=None, metavar="WxH",
                   help="train on WxH crops (multiples of 8) instead of whole images (default: whole)")
    t.add_argument("--crop-crook", type=float, default=0.5,
                   help="share of the crops centred on a crook cell when the image has one (default: 0.5)")
    t.add_argument("--crop-canker", type=float, default=0.2,
                   help="share of the crops centred on a canker cell when the image has one (default: 0.2)")
    t.add_argument("--crook-pos-weight", type=float, default=POS_WEIGHT,
                   help=f"BCE weight of crook cells (default: {POS_WEIGHT:g}, as canker's)")
    t.add_argument("--dice", type=float, default=0.0, help="weight of a soft-Dice term on the crook map (default: 0)")
    e = sub.add_parser("export")
    e.add_argument("checkpoint")
    e.add_argument("--out", default="symptoms.onnx")
    e.add_argument("--calibrate", metavar="DATASET",
                   help="choose the logit offset on this dataset's train split (default: log(POS_WEIGHT))")
    e.add_argument("--per-class-offset", action="store_true",
                   help="with --calibrate: one offset per class (crook, canker)")
    e.add_argument("--score-thresholds", metavar="CROOK,CANKER",
                   help="write the runner's per-class score thresholds into the metadata (class_score_thresholds; "
                        "a configuration's class_score_thresholds still wins)")
    e.add_argument("--mask-thresholds", metavar="CROOK,CANKER",
                   help="the same for the mask thresholds (class_mask_thresholds)")
    args = ap.parse_args()
    train(args) if args.verb == "train" else export(args)


if __name__ == "__main__":
    main()
